"""The installed package: imported from site-packages (not the source tree), the bundled model
inside it, the version, the devices; and the wheel installs into a fresh venv and works from a
folder outside the source tree.

DVANET_WHEEL: a wheel already built (.ci/run builds one); otherwise this test builds it with
`pip wheel` (the persistent build folder and ccache keep that short)."""
import glob
import os
import shutil
import subprocess
import sys
import venv

import numpy as np

from conftest import DATA, REPO, run_tool


def test_imported_from_the_installed_package(dvanet):
    path = os.path.abspath(dvanet.__file__)
    assert not path.startswith(os.path.join(REPO, "python")), path
    assert "site-packages" in path
    assert dvanet.bundled_model().startswith(os.path.dirname(path))
    with open(os.path.join(REPO, "pyproject.toml")) as f:
        assert f'version = "{dvanet.__version__}"' in f.read()
    for n in ("_dvanet.pyi", "py.typed", "__init__.py", "_errors.py"):
        assert os.path.isfile(os.path.join(os.path.dirname(path), n)), n


def test_list_devices(dvanet):
    ds = dvanet.list_devices()
    assert len(ds) >= 1 and [d.index for d in ds] == list(range(len(ds)))
    for d in ds:
        assert d.platform and d.name and d.type in ("CPU", "GPU", "ACCELERATOR", "OTHER") and d.global_mem > 0
        assert isinstance(d.vendor, str)


def test_wheel_in_fresh_venv_outside_the_source_tree(tmp_path):
    wheel = os.environ.get("DVANET_WHEEL")
    if not wheel:
        env = dict(os.environ)
        if shutil.which("ccache") and "CMAKE_ARGS" not in env:  # as .ci/run and README build it
            env.update(CMAKE_ARGS="-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache",
                       CCACHE_BASEDIR=os.path.dirname(REPO), CCACHE_NOHASHDIR="true")
        run_tool([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"), REPO], env=env)
        wheel = glob.glob(str(tmp_path / "dist" / "dvanet-*.whl"))[0]
    venv.create(tmp_path / "v", with_pip=True)
    py = str(tmp_path / "v" / "bin" / "python")
    run_tool([py, "-m", "pip", "install", "-q", wheel])
    work = tmp_path / "elsewhere"
    work.mkdir()
    left = os.path.join(DATA, "bundled", "pad_100x80", "left.png")
    right = os.path.join(DATA, "bundled", "pad_100x80", "right.png")
    code = ("import dvanet, os, sys\n"
            "assert dvanet.__file__.startswith(sys.prefix), dvanet.__file__\n"
            "m = dvanet.Model()\n"
            "assert m.weights.startswith(sys.prefix), m.weights\n"
            f"r = m.run(dvanet.read_image({left!r}), dvanet.read_image({right!r}))\n"
            "dvanet.write_pfm('d.pfm', r.disparity)\n"
            "print(dvanet.__version__, r.disparity.shape)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run([py, "-c", code], cwd=str(work), capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("(80, 100)")
    # the same disparity as this process's package gives
    import dvanet
    here = dvanet.Model().run(dvanet.read_image(left), dvanet.read_image(right)).disparity
    assert np.array_equal(dvanet.read_pfm(work / "d.pfm"), here)
