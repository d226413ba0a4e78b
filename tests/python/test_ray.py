"""examples/ray_batch.py on a local Ray with 2 CPUs on 4 small pairs: its outputs are byte for byte
dvanet_cl's (--no-color) on the same pairs."""
import os
import subprocess
import sys
import time

import numpy as np

from conftest import DATA, DEVICE, REPO, build_tool, run_tool


def write_ppm(path, im):
    with open(path, "wb") as f:
        f.write(b"P6\n%d %d\n255\n" % (im.shape[1], im.shape[0]) + im.tobytes())


def test_ray_batch_equals_cli(dvanet, tmp_path):
    exe = build_tool("dvanet_cl")
    l = dvanet.read_image(os.path.join(DATA, "bundled", "crop_128x96", "left.png"))
    r = dvanet.read_image(os.path.join(DATA, "bundled", "crop_128x96", "right.png"))
    (tmp_path / "L").mkdir()
    (tmp_path / "R").mkdir()
    for k in range(4):  # 4 different 64x64 crops
        y, x = 8 * k, 16 * k
        write_ppm(tmp_path / "L" / f"p{k}.ppm", np.ascontiguousarray(l[y:y + 64, x:x + 64]))
        write_ppm(tmp_path / "R" / f"p{k}.ppm", np.ascontiguousarray(r[y:y + 64, x:x + 64]))
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, os.path.join(REPO, "examples", "ray_batch.py"), "--left-dir",
                        str(tmp_path / "L"), "--right-dir", str(tmp_path / "R"), "-o", str(tmp_path / "ray"),
                        "--num-cpus", "2", "--workers", "2", "-d", str(DEVICE)],
                       capture_output=True, text=True, cwd=str(tmp_path), timeout=600)
    print(f"ray_batch.py: {time.monotonic() - t0:.1f} s\n{p.stdout}")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "4 of 4 pairs written" in p.stdout
    run_tool([exe, "-q", "--no-color", "-d", str(DEVICE), "--left-dir", str(tmp_path / "L"), "--right-dir",
              str(tmp_path / "R"), "-o", str(tmp_path / "cli")])
    cli = sorted(os.listdir(tmp_path / "cli"))
    assert cli == sorted(os.listdir(tmp_path / "ray")) and len(cli) == 12, cli
    for n in cli:
        assert (tmp_path / "cli" / n).read_bytes() == (tmp_path / "ray" / n).read_bytes(), n
