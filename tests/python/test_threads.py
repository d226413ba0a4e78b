"""The GIL is released in Model.run: two Models in two threads are inside the library at the same
time (their device-work intervals, measured by the library with Python's monotonic clock, overlap;
no wall-time assertion). One Model entered from two threads raises BusyError."""
import threading
import time

import numpy as np

from conftest import DEVICE


def test_two_models_run_concurrently(dvanet, small_pair):
    models = [dvanet.Model(device=DEVICE) for _ in range(2)]
    for m in models:
        m.run(*small_pair)  # warm: buffers planned, programs loaded
    results, errors = [None, None], []
    go = threading.Barrier(2)

    def work(i):
        try:
            go.wait()
            results[i] = models[i].run(*small_pair)
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    a, b = results
    print(f"intervals: [{a.started:.3f}, {a.finished:.3f}] and [{b.started:.3f}, {b.finished:.3f}]")
    # both were inside the library at once: impossible if run() held the GIL
    assert max(a.started, b.started) < min(a.finished, b.finished)
    assert np.array_equal(a.disparity, b.disparity)  # and they did not disturb each other


def test_main_thread_progresses_while_run_works(dvanet, bundled, small_pair):
    """While a run is in the library, the main thread keeps executing Python code."""
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("r", bundled.run(*small_pair)))
    ticks = []
    t.start()
    while t.is_alive():
        ticks.append(time.monotonic())
        time.sleep(0.002)
    t.join()
    r = box["r"]
    inside = [x for x in ticks if r.started < x < r.finished]
    assert len(inside) >= 5, (len(inside), r.finished - r.started)


def test_one_model_from_two_threads_raises_busy(dvanet, small_pair):
    m = dvanet.Model(device=DEVICE)
    box, entering = {}, threading.Event()

    def first():
        entering.set()
        box["r"] = m.run(*small_pair)  # ~0.5 s on PoCL

    t = threading.Thread(target=first)
    t.start()
    entering.wait()
    time.sleep(0.05)  # the first thread is inside run() by now (it takes far longer than this)
    busy = None
    tiny = np.zeros((32, 32), np.uint8)
    while t.is_alive() and busy is None:
        try:
            m.run(tiny, tiny)
        except dvanet.BusyError as e:
            busy = e
    t.join()
    assert busy is not None, "the second thread was never refused"
    assert "already running in another thread" in str(busy) and isinstance(busy, RuntimeError)
    assert box["r"].disparity.shape == (64, 96)  # the first run was not disturbed
    assert box["r"].started < box["r"].finished
    m.run(tiny, tiny)  # and the Model is usable again
