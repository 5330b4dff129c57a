"""Loaded by every Python process started with ``PYTHONPATH=docs/measurements/stall_dump`` (see
``restart_stall.py``): in the plant_sim process alone, with ``VSC_FH_DIR`` set, ``faulthandler`` dumps every
thread's Python stack into ``VSC_FH_DIR/<pid>.txt`` every 0.1 s from ``VSC_FH_DELAY`` s (4.5) after the start.
faulthandler's watchdog thread needs no GIL, so a main thread blocked inside a C call shows where it is."""
import os

try:
    _cmdline = open("/proc/self/cmdline", "rb").read()
except OSError:
    _cmdline = b""
if b"vsc_ros.ros.nodes.plant_sim" in _cmdline and os.environ.get("VSC_FH_DIR"):
    import faulthandler
    import threading
    import time

    _out = open(os.path.join(os.environ["VSC_FH_DIR"], f"{os.getpid()}.txt"), "w")

    def _arm():
        _out.write(f"armed {time.time()}\n")
        _out.flush()
        faulthandler.dump_traceback_later(0.1, repeat=True, file=_out)

    _timer = threading.Timer(float(os.environ.get("VSC_FH_DELAY", "4.5")), _arm)
    _timer.daemon = True
    _timer.start()
