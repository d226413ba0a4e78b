<?xml version="1.0"?>
<opencv_storage>
<K1 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    100. 0. 6.3500000000000000e+01 0. 100. 4.7500000000000000e+01 0. 0.
    1.</data></K1>
<D1 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    0. 0. 0. 0. 0.</data></D1>
<K2 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    100. 0. 6.3500000000000000e+01 0. 100. 4.7500000000000000e+01 0. 0.
    1.</data></K2>
<D2 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    0. 0. 0. 0. 0.</data></D2>
<R type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    9.9943757148074130e-01 -1.5296149667630529e-02
    -2.9842394642916159e-02 1.4696225913754610e-02
    9.9968753971152291e-01 -2.0219888461960229e-02
    3.0142356519854120e-02 1.9769945646553291e-02 9.9935008259996772e-01</data></R>
<T type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -9.9943757148074130e-02 -1.4696225913754610e-03
    -3.0142356519854124e-03</data></T>
<image_width>128</image_width>
<image_height>96</image_height>
</opencv_storage>
