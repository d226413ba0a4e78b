#!/usr/bin/python3
"""Every module and system file the test suite's Python code needs comes from a package that
the README's first command installs (the same list as .ci/run's first PKGS line, checked here).

A fresh machine has only those packages. A Python import or a data path that some other
package happens to provide on the machine where the suite last passed makes the suite pass
there and fail everywhere else (python3-skimage's photographs once did). This check reads, with
`ast`, the Python code that CTest and the CI stages run under Debian's /usr/bin/python3:
  * the entry points below and, transitively, the project modules they import;
  * the Python heredocs (`python3 - ... <<'TAG'`) of the shell scripts below;
and for each imported top-level module that is neither the standard library nor the project's
own, asks dpkg which package installs the file Python would load; that package must be in
that list, or the import must be optional (inside `try: ... except ImportError`), or listed
in OPTIONAL below with its reason. Absolute /usr paths written in that code (data files) are
checked the same way.

Exit 0 when all is installed by the README's command; 1 with one line per finding; 2 on a usage error.
Run: /usr/bin/python3 tools/ci/check_deps.py [--root DIR] [--selftest]   (CTest: ci_dependencies)
"""
import ast
import importlib.util
import os
import re
import subprocess
import sys

# Python run by the suite under /usr/bin/python3 (tools/run_python_tests.sh, tools/package/*).
ENTRY_POINTS = ["tools/synth/test_synth.py", "tools/eval/wrde_numpy.py",
                "tools/reference/check_official.py"]
SHELL_SCRIPTS = ["tools/package/check_install.sh", "tools/package/check_device_bundle.sh",
                 "tools/package/check_deb.sh", "tools/package/ci_stage.sh", ".ci/run"]
# Needed by code the suite imports, but never on the suite's path; each with the reason.
OPTIONAL = {
    "torch": "tools/reference/check_official.py only; tools/run_python_tests.sh reports "
             "python_reference as skipped when /usr/bin/python3 has no torch (CI installs none)",
    "/usr/lib/python3/dist-packages/skimage/data": "training photographs (synth.load_photos); the "
             "suite's generator tests use photographs they make, and CTest runs them with "
             "DVANET_SYNTH_PHOTOS pointing at no folder, so a read of this path fails the suite",
}


def readme_packages(root):
    """The Debian packages of the README's first command (`apt-get install -y ... &&`), which must
    be exactly .ci/run's first PKGS list: a fresh machine with only these passes the README's test
    command, so the suite's Python code may need nothing else."""
    text = open(os.path.join(root, "README.md")).read()
    m = re.search(r"apt-get install -y ([^&\n]+)&&", text)
    if not m:
        raise SystemExit("check_deps: no `apt-get install -y ... &&` command in README.md")
    pkgs = set(m.group(1).split())
    with open(os.path.join(root, ".ci/run")) as f:
        first = next((re.match(r'\s*PKGS="([^"]*)"', line) for line in f
                      if re.match(r'\s*PKGS="', line)), None)
    if first is None or set(first.group(1).split()) != pkgs:
        raise SystemExit("check_deps: .ci/run's first PKGS list is not the README's package list: "
                         f"{sorted(set(first.group(1).split()) ^ pkgs) if first else 'none found'}")
    return pkgs


def heredocs(path):
    """The Python sources fed to `python3 - ... <<'TAG'` (or "$py" - ...) in a shell script."""
    out, text = [], open(path).read()
    for m in re.finditer(r"(?:python3?|\"\$py\"|\$py)\s+-[^\n]*<<-?'?(\w+)'?[^\n]*\n(.*?)\n\s*\1\n",
                         text, re.S):
        out.append(m.group(2))
    return out


def optional_nodes(tree):
    """Import nodes inside a try whose handlers catch ImportError / ModuleNotFoundError."""
    opt = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try):
            names = set()
            for h in node.handlers:
                for n in ast.walk(h.type) if h.type is not None else []:
                    if isinstance(n, ast.Name):
                        names.add(n.id)
            if names & {"ImportError", "ModuleNotFoundError", "Exception"}:
                for stmt in node.body:
                    for n in ast.walk(stmt):
                        if isinstance(n, (ast.Import, ast.ImportFrom)):
                            opt.add(id(n))
    return opt


def scan(source, where):
    """(imports: {module: optional?}, /usr paths) of one Python source."""
    tree = ast.parse(source, where)
    opt = optional_nodes(tree)
    mods, paths = {}, set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                top = a.name.split(".")[0]
                mods[top] = mods.get(top, True) and id(node) in opt
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            top = node.module.split(".")[0]
            mods[top] = mods.get(top, True) and id(node) in opt
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if re.fullmatch(r"/usr/(lib|share)/[\w./+-]+", node.value):
                paths.add(node.value)
    return mods, paths


def local_module(root, name, near):
    """The project file a bare `import name` resolves to (the scripts put their own folder and
    sibling tools/ folders on sys.path), or None."""
    for d in [near] + [os.path.join(root, "tools", x) for x in sorted(os.listdir(os.path.join(root, "tools")))]:
        p = os.path.join(d, name + ".py")
        if os.path.isfile(p):
            return p
    return None


def owner(path):
    r = subprocess.run(["dpkg", "-S", path], capture_output=True, text=True)
    if r.returncode != 0:
        return None
    return {line.split(":")[0].strip() for line in r.stdout.splitlines() if ":" in line}


def check(root, pkgs, extra_sources=()):
    """(findings, number of sources, number of third-party imports) for the tree at root."""
    findings, seen_files = [], set()
    sources = list(extra_sources)  # (where, text, folder)
    todo = [os.path.join(root, p) for p in ENTRY_POINTS]
    while todo:
        p = todo.pop()
        if p in seen_files:
            continue
        seen_files.add(p)
        sources.append((os.path.relpath(p, root), open(p).read(), os.path.dirname(p)))
        mods, _ = scan(sources[-1][1], p)
        for m in mods:
            lp = local_module(root, m, os.path.dirname(p))
            if lp:
                todo.append(lp)
    for s in SHELL_SCRIPTS:
        p = os.path.join(root, s)
        if not os.path.isfile(p):
            findings.append(f"{s}: listed in check_deps.py but missing")
            continue
        for i, h in enumerate(heredocs(p)):
            sources.append((f"{s} (Python heredoc {i + 1})", h, os.path.dirname(p)))
    n_mods = 0
    for where, text, folder in sources:
        mods, paths = scan(text, where)
        for m, optional in sorted(mods.items()):
            if m in sys.stdlib_module_names or m == "__future__" or local_module(root, m, folder):
                continue
            n_mods += 1
            if optional or m in OPTIONAL:
                continue
            spec = importlib.util.find_spec(m)
            if spec is None or not (spec.origin or spec.submodule_search_locations):
                findings.append(f"{where}: imports {m}, which {sys.executable} cannot find")
                continue
            f = spec.origin if spec.origin not in (None, "namespace") else \
                list(spec.submodule_search_locations)[0]
            own = owner(os.path.realpath(f)) or owner(f)
            if not own:
                findings.append(f"{where}: imports {m} from {f}, which no Debian package installs "
                                f"(pip?); the README cannot install it")
            elif not own & pkgs:
                findings.append(f"{where}: imports {m} from package {', '.join(sorted(own))}, "
                                f"which the README does not install")
        for p in sorted(paths):
            if any(p == o or p.startswith(o.rstrip("/") + "/") for o in OPTIONAL if o.startswith("/")):
                continue
            own = owner(p)
            if not own:
                findings.append(f"{where}: reads {p}, which no installed Debian package provides")
            elif not own & pkgs:
                findings.append(f"{where}: reads {p} from package {', '.join(sorted(own))}, "
                                f"which the README does not install")
    return findings, len(sources), n_mods


def selftest(root, pkgs):
    """The check can fail: without python3-numpy in the list, or with an import nothing provides,
    or a /usr path of a package outside the list, it must report exactly that."""
    f, _, _ = check(root, pkgs - {"python3-numpy"})
    assert any("imports numpy" in x and "python3-numpy" in x for x in f), f
    planted = ("planted.py", "import dvanet_no_such_module_xyz\n"
               "P = '/usr/share/doc/dpkg/copyright'\n", root)
    f, _, _ = check(root, pkgs - {"dpkg"}, [planted])
    assert any("dvanet_no_such_module_xyz" in x and "cannot find" in x for x in f), f
    assert any("/usr/share/doc/dpkg/copyright" in x and "package dpkg" in x for x in f), f
    opt = ("planted.py", "try:\n    import dvanet_no_such_module_xyz\nexcept ImportError:\n"
           "    pass\n", root)
    f, _, _ = check(root, pkgs, [opt])
    assert not f, f
    print("check_deps: self-test OK (missing package, unknown import, foreign /usr path caught; "
          "guarded import accepted)")


def main(argv):
    root, self_test = os.getcwd(), False
    while argv:
        if argv[0] == "--root" and len(argv) >= 2:
            root, argv = argv[1], argv[2:]
        elif argv[0] == "--selftest":
            self_test, argv = True, argv[1:]
        else:
            print(__doc__.strip().splitlines()[-1], file=sys.stderr)
            return 2
    pkgs = readme_packages(root)
    if self_test:
        selftest(root, pkgs)
    findings, n_src, n_mods = check(root, pkgs)
    for f in findings:
        print("check_deps:", f)
    print(f"check_deps: {n_src} Python sources, {n_mods} third-party imports, "
          f"{len(pkgs)} packages in the README's command: {'OK' if not findings else f'{len(findings)} finding(s)'}")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
