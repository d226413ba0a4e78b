#!/usr/bin/python3
"""Rules every kernel file in cl/ keeps, which one driver's compiler misses and another's refuses:

  * every helper function (a function that is not a __kernel) is `static inline`: C99 `inline`
    alone is an inline definition with no external one, so a compiler that does not inline a call
    leaves an unresolved symbol (ptxas: "Unresolved extern function 'wino_input_channel'");
  * no helper takes `restrict` parameters: inlined, they become llvm.experimental.noalias.scope.decl
    calls, which oclgrind 21.10 cannot run ("Undefined external function"); the kernels' own
    parameters carry restrict.

Definitions are found by their shape (a line that starts a function definition at file level, also
inside a #define body); `--selftest` first checks that planted violations are found.
Exit status 1 with each violation named (file:line), 0 when there is none.
"""
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
# A function definition head at file level (or a macro body's first line): qualifiers, a return
# type, a name, '(' -- and not a statement (return, if, for ...), a declaration with '=' or a call.
DEF = re.compile(r"^\s*((?:static\s+|inline\s+|__attribute__\(\(\w+\)\)\s+)*)"
                 r"((?:__kernel\s+(?:__attribute__\(\([^)]*\)\)\s+)?)?(?:const\s+)?[A-Za-z_]\w*\s+\**\s*)"
                 r"([A-Za-z_]\w*)\s*\(")
NOT_TYPES = {"return", "if", "for", "while", "switch", "else", "case", "do", "sizeof", "define", "undef", "include",
             "pragma", "error", "elif", "ifdef", "ifndef", "endif"}


def definitions(text):
    """(line number, qualifiers, is_kernel, name, parameter text) of each function definition."""
    lines = text.split("\n")
    out = []
    depth = 0
    for i, line in enumerate(lines):
        code = line.split("//")[0]
        in_macro_body = i > 0 and lines[i - 1].rstrip().endswith("\\")
        if depth == 0 or in_macro_body:
            m = DEF.match(code)
            if m and m.group(2).split()[0] not in NOT_TYPES and "=" not in code[:m.end()]:
                # the parameter list, up to the matching ')', possibly over several lines
                rest, j, params, level = code[m.end():], i, "", 1
                while True:
                    for ch in rest:
                        level += ch == "("
                        level -= ch == ")"
                        if level == 0:
                            break
                        params += ch
                    if level == 0 or j + 1 >= len(lines):
                        break
                    j += 1
                    rest = lines[j].split("//")[0]
                tail = "\n".join(lines[j:j + 2])
                after = tail[tail.find(")") + 1:] if ")" in tail else ""
                if after.lstrip().startswith(("{", "\\")) or "{" in after.split(";")[0]:
                    out.append((i + 1, m.group(1), "__kernel" in m.group(2), m.group(3), params))
        if not in_macro_body:
            depth += code.count("{") - code.count("}")
            depth = max(depth, 0)
    return out


def check_text(name, text):
    bad = []
    for ln, quals, kernel, fname, params in definitions(text):
        if kernel:
            continue
        if not re.search(r"\bstatic\b", quals) or not re.search(r"\binline\b", quals):
            bad.append(f"{name}:{ln}: helper '{fname}' is not 'static inline'")
        if re.search(r"\brestrict\b", params):
            bad.append(f"{name}:{ln}: helper '{fname}' has restrict parameters")
    return bad


def selftest():
    planted = {
        "inline float f(float x) { return x; }\n": "is not 'static inline'",
        "float g(float x) {\n  return x;\n}\n": "is not 'static inline'",
        "#define MK(name) \\\n  inline void name(float* d) { \\\n    d[0] = 0; \\\n  }\n": "is not 'static inline'",
        "static inline void h(__global const float* restrict p,\n                     int n) { }\n": "restrict parameters",
    }
    clean = ("static inline float f(float x) { return x; }\n"
             "static inline __attribute__((always_inline)) void g(__global float* p) { p[0] = 1.0f; }\n"
             "__kernel void k(__global const float* restrict a, __global float* restrict b) {\n"
             "  const float v = f(a[0]);\n  if (v > 0.0f) b[0] = v;\n  for (int i = 0; i < 2; ++i) g(b);\n}\n")
    ok = not check_text("clean.cl", clean)
    for text, want in planted.items():
        got = check_text("planted.cl", text)
        if not any(want in g for g in got):
            print(f"check_cl --selftest: missed ({want}) in:\n{text}", file=sys.stderr)
            ok = False
    print("check_cl --selftest:", "OK" if ok else "FAILED")
    return 0 if ok else 1


def main(argv):
    if "--selftest" in argv and selftest() != 0:
        return 1
    cl_dir = os.path.join(REPO, "cl")
    bad, n_defs, files = [], 0, sorted(f for f in os.listdir(cl_dir) if f.endswith(".cl"))
    for f in files:
        text = open(os.path.join(cl_dir, f)).read()
        n_defs += len(definitions(text))
        bad += check_text("cl/" + f, text)
    for b in bad:
        print("check_cl:", b)
    print(f"check_cl: {len(files)} files, {n_defs} function definitions, {len(bad)} violation(s)")
    return 1 if bad or n_defs == 0 else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
