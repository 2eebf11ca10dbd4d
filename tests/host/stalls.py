"""A host that stalls: one SCHED_FIFO 99 thread per vCPU that spins for
LO..HI ms every 1-4 s, so every process on that vCPU stands still meanwhile,
the way a shared VM's vCPU stalls when the hypervisor takes it away.

    python3 tests/host/stalls.py LO_MS HI_MS     # runs until killed (root)

Run the realtime tests beside it to see them hold on a host that is not
quiet (docs/design/hosts.md, "What a realtime test asserts")."""

import os
import random
import sys
import time


def stall_forever(cpu, lo_ms, hi_ms):
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
    rng = random.Random(cpu)
    while True:
        time.sleep(rng.uniform(1.0, 4.0))
        end = time.monotonic() + rng.uniform(lo_ms, hi_ms) / 1000
        while time.monotonic() < end:
            pass


def main():
    lo_ms, hi_ms = float(sys.argv[1]), float(sys.argv[2])
    children = []
    for cpu in sorted(os.sched_getaffinity(0)):
        pid = os.fork()
        if pid == 0:
            stall_forever(cpu, lo_ms, hi_ms)
        children.append(pid)
    try:
        for pid in children:
            os.waitpid(pid, 0)
    finally:
        for pid in children:
            try:
                os.kill(pid, 9)
            except ProcessLookupError:
                pass


if __name__ == "__main__":
    main()
