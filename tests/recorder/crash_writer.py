"""The crash-salvage test's child: record continuously until killed, reporting progress.

``python -m tests.recorder.crash_writer PATH FLUSH_S``: prints ``ready``, then records message
k on ``/crash/seq`` (``{"k": k, "t": monotonic}``) about 500 times a second (~25 kB/s: a 64 kB
chunk takes seconds to fill, so only the periodic flush puts messages on disk), and every 10 ms
prints ``k t``: messages 0..k were handed to the recorder by
monotonic time t (CLOCK_MONOTONIC is the same clock in the parent).
"""

from __future__ import annotations

import sys
import time

from groundstation.recorder import Recorder


def main(path: str, flush_s: float) -> None:
    rec = Recorder(path, flush_s=flush_s, on_error=lambda why: print("error", why, flush=True))
    print("ready", flush=True)
    k = 0
    next_report = 0.0
    while True:
        t = time.monotonic()
        rec.write("/crash/seq", time.time_ns(), {"k": k, "t": t})
        if t >= next_report:
            print(k, repr(t), flush=True)
            next_report = t + 0.01
        k += 1
        time.sleep(0.002)


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
