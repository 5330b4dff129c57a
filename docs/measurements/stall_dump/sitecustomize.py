"""Loaded by every Python process started with ``PYTHONPATH=docs/measurements/stall_dump`` (see
``restart_stall.py``): in the processes whose command line names one of ``VSC_FH_MATCH`` (comma-separated
module names, default ``vsc_ros.ros.nodes.plant_sim``), with ``VSC_FH_DIR`` set, ``faulthandler`` dumps every
thread's Python stack into ``VSC_FH_DIR/<pid>.txt`` every ``VSC_FH_EVERY`` s (0.1) from ``VSC_FH_DELAY`` s
(4.5) after the start. faulthandler's watchdog thread needs no GIL, so a main thread blocked inside a C call
shows where it is."""
import os

try:
    _cmdline = open("/proc/self/cmdline", "rb").read()
except OSError:
    _cmdline = b""
_match = os.environ.get("VSC_FH_MATCH", "vsc_ros.ros.nodes.plant_sim").encode().split(b",")
if os.environ.get("VSC_FH_DIR") and any(name and name in _cmdline for name in _match):
    import faulthandler
    import threading
    import time

    _out = open(os.path.join(os.environ["VSC_FH_DIR"], f"{os.getpid()}.txt"), "w")
    _out.write(_cmdline.replace(b"\0", b" ").decode(errors="replace") + "\n")

    def _arm():
        _out.write(f"armed {time.time()} monotonic {time.monotonic()}\n")
        _out.flush()
        faulthandler.dump_traceback_later(float(os.environ.get("VSC_FH_EVERY", "0.1")), repeat=True, file=_out)

    _timer = threading.Timer(float(os.environ.get("VSC_FH_DELAY", "4.5")), _arm)
    _timer.daemon = True
    _timer.start()
