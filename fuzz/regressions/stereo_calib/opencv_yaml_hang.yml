%YAML:1.rtavix
   rows:-avix
ws:-1
   cÿ2222222296
