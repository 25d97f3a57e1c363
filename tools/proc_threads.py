#!/usr/bin/env python3
"""Per-thread CPU time of a process from /proc/PID/task/*/stat: utime + stime (fields 14 and
15, clock ticks of os.sysconf("SC_CLK_TCK")), summed by thread name. Used by tools/bench-loop
and the soak (tests/vcan/soak_driver.py).
  tools/proc_threads.py PID   prints "NAME TICKS" per thread name
"""
import os
import sys


def cpu_ticks(pid):
    """{thread name: utime + stime in clock ticks}; threads that end meanwhile are skipped."""
    ticks = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                stat = f.read()
        except (FileNotFoundError, ProcessLookupError):
            continue
        # The name is in parentheses and may hold spaces or ')': split at the last ')'.
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()  # fields[0] is field 3 (state)
        ticks[name] = ticks.get(name, 0) + int(fields[11]) + int(fields[12])
    return ticks


if __name__ == "__main__":
    if len(sys.argv) != 2 or not sys.argv[1].isdigit():
        sys.exit("usage: tools/proc_threads.py PID")
    try:
        for name, value in cpu_ticks(int(sys.argv[1])).items():
            print(name, value)
    except FileNotFoundError:
        sys.exit(f"tools/proc_threads.py: no process {sys.argv[1]}")
