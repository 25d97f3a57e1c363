"""The soak's operator (tests/vcan/test_daemon_soak.sh): for --duration seconds of wall time it
talks to a running stagectld over its control socket and to stagectl-emu by signals.

- Traffic: `status` on one kept connection at every step; `metrics`, `params` and `config` on
  fresh connections now and then; a malformed line and an unknown command, which must be answered
  with an error while everything else goes on.
- Motion: while the stage is enabled and idle, a random move (target and peak velocity) or, every
  fifth time, the profile file --profile.
- Faults: every --fault-every seconds SIGUSR1 to the emulator, which injects the next fault of its
  list (drop, corrupt, fault-bit, in turn). The fault must latch with the expected cause, and the
  safe state must hold: no cycle closed, the loop still answering. Then the operator's recovery:
  the drive's fault reset (SIGUSR2), `clear-fault`, `enable`.
- Watched throughout: θ (applied and the learner's) inside learning.trust_region, the daemon's
  RSS, open file descriptors and threads (/proc), and the per-thread CPU time.

Writes a JSON report (--report) and exits 0; the checks on it are the shell script's. A step that
cannot go on (no reply within the timeout, a fault that never latched) raises: exit 1 with the
reason.
"""

import argparse
import json
import os
import random
import re
import signal
import socket
import sys
import time

sys.dont_write_bytecode = True  # no __pycache__ in the source tree
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))
import proc_threads  # noqa: E402  (tools/proc_threads.py: per-thread CPU time from /proc)

FAULTS = ["drop", "corrupt", "fault-bit"]
EXPECTED_CAUSE = {"drop": "encoder_timeout", "corrupt": "encoder_timeout", "fault-bit": "drive_fault"}


class Client:
    """JSON lines over the control socket (docs/control.md)."""

    def __init__(self, path, timeout_s):
        self.path = path
        self.timeout_s = timeout_s
        self.next_id = 0
        self.sock = None
        self.buffer = b""
        self.requests = 0
        self.errors = 0

    def _connect(self):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(self.timeout_s)
        s.connect(self.path)
        return s

    def _read_line(self, s, buffer):
        while b"\n" not in buffer:
            chunk = s.recv(1 << 16)
            if not chunk:
                raise RuntimeError("the daemon closed the control connection")
            buffer += chunk
        line, _, rest = buffer.partition(b"\n")
        return json.loads(line), rest

    def raw(self, line, fresh=False):
        """Sends one raw line, returns the parsed reply."""
        self.requests += 1
        if fresh:
            s = self._connect()
            try:
                s.sendall(line)
                reply, _ = self._read_line(s, b"")
            finally:
                s.close()
        else:
            if self.sock is None:
                self.sock = self._connect()
            self.sock.sendall(line)
            reply, self.buffer = self._read_line(self.sock, self.buffer)
        if not reply.get("ok"):
            self.errors += 1
        return reply

    def call(self, cmd, args=None, fresh=False):
        self.next_id += 1
        request = {"id": self.next_id, "cmd": cmd}
        if args is not None:
            request["args"] = args
        reply = self.raw((json.dumps(request) + "\n").encode(), fresh)
        if reply.get("id") != self.next_id:
            raise RuntimeError(f"reply to {cmd} has id {reply.get('id')}, sent {self.next_id}")
        return reply


def must(reply, what):
    if not reply.get("ok"):
        raise RuntimeError(f"{what} failed: {reply.get('error')}")
    return reply


def proc_numbers(pid):
    """VmRSS, its anonymous and file-backed parts and the locked memory [kB], threads, open file
    descriptors, and CPU ticks per thread name."""
    fields = {"VmRSS:": "rss_kb", "RssAnon:": "rss_anon_kb", "RssFile:": "rss_file_kb",
              "VmLck:": "locked_kb", "Threads:": "threads"}
    numbers = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            parts = line.split()
            if parts and parts[0] in fields:
                numbers[fields[parts[0]]] = int(parts[1])
    numbers["fds"] = len(os.listdir(f"/proc/{pid}/fd"))
    numbers["cpu_ticks"] = proc_threads.cpu_ticks(pid)
    return numbers


def trust_region(config_yaml):
    """learning.trust_region from the `config` reply's YAML: {basis: [lo, hi]}."""
    block = re.search(r"^  trust_region:\n((?:    .*\n)+)", config_yaml, re.M)
    if not block:
        raise RuntimeError("no learning.trust_region in the running configuration")
    region = {}
    for line in block.group(1).splitlines():
        m = re.match(r"\s+(\w+): \[([^,\]]+), ([^\]]+)\]", line)
        if m:
            region[m.group(1)] = [float(m.group(2)), float(m.group(3))]
    return region


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--socket", required=True)
    ap.add_argument("--daemon-pid", type=int, required=True)
    ap.add_argument("--emu-pid", type=int, required=True)
    ap.add_argument("--duration", type=float, required=True)
    ap.add_argument("--fault-every", type=float, required=True)
    ap.add_argument("--burst-frames", type=int, required=True)
    ap.add_argument("--profile", required=True)
    ap.add_argument("--limit", type=float, required=True, help="moves stay within ±limit [m]")
    ap.add_argument("--report", required=True)
    ap.add_argument("--timeout", type=float, default=30.0, help="per reply and per state wait [s]")
    a = ap.parse_args()
    rng = random.Random(11)
    client = Client(a.socket, a.timeout)
    report = {"faults": [], "theta_outside": [], "proc": [], "moves": 0, "profiles": 0,
              "refused_motion": [], "bad_requests_answered": 0}

    def status():
        r = client.call("status")
        if not r["ok"]:
            raise RuntimeError("status failed: " + r["error"])
        return r["data"]

    def wait_for(what, pred, timeout=None):
        end = time.monotonic() + (timeout or a.timeout)
        while True:
            s = status()
            if pred(s):
                return s
            if time.monotonic() > end:
                raise RuntimeError(f"timed out waiting for {what}: state {s['state']}, "
                                   f"cause {s['safety']['cause']}, motion {s['motion']['state']}")
            time.sleep(0.05)

    def wait_for_rest():
        # At rest: the measured position moves less than 1 mm/s over at least 50 samples. The
        # coast is physics, so its limit is in the stage's time, not the wall's: from 1 m/s at
        # τ = m/c = 0.1 s it takes τ ln(1000) ≈ 0.7 s (6 900 samples) to reach 1 mm/s; 4 s of
        # samples allowed. Lockstep in User-Mode Linux on a loaded machine closes as few as
        # ~100 samples per wall second, so the wall-time limit only catches a loop that stopped.
        rest_within_samples = 40_000
        first = last = status()
        stalled_since = time.monotonic()
        while last["cycle"] - first["cycle"] < rest_within_samples:
            time.sleep(0.1)
            s = status()
            dk = s["cycle"] - last["cycle"]
            if dk > 0:
                stalled_since = time.monotonic()
            elif time.monotonic() - stalled_since > a.timeout:
                raise RuntimeError(f"no loop cycle for {a.timeout} s while waiting for rest")
            if dk >= 50:
                dx = s["motion"]["measured_position_m"] - last["motion"]["measured_position_m"]
                if abs(dx) / (dk * 1e-4) < 1e-3:
                    return s
                last = s
        raise RuntimeError(f"the stage did not come to rest within {rest_within_samples} samples")

    def proc_sample(label):
        p = proc_numbers(a.daemon_pid)
        p["label"] = label
        p["t"] = time.monotonic() - t0
        report["proc"].append(p)

    t0 = time.monotonic()
    s = wait_for("the start-up enable", lambda s: s["state"] == "enabled", 120)
    region = trust_region(client.call("config", fresh=True)["data"]["yaml"])
    report["trust_region"] = region
    theta_range = {k: [float("inf"), float("-inf")] for k in region}
    proc_sample("ready")

    def watch_theta(s):
        for which in ("applied", "learner"):
            for k, v in s["theta"][which].items():
                lo, hi = region[k]
                theta_range[k][0] = min(theta_range[k][0], v)
                theta_range[k][1] = max(theta_range[k][1], v)
                if not lo <= v <= hi:
                    report["theta_outside"].append({"which": which, "basis": k, "value": v})

    steps = 0
    next_fault_t = a.fault_every
    fault_index = 0
    warm_sampled = False
    while time.monotonic() - t0 < a.duration:
        steps += 1
        s = status()
        watch_theta(s)
        if steps % 10 == 0:
            must(client.call("metrics", fresh=True), "metrics")
            must(client.call("params"), "params")
        if steps % 50 == 0:
            must(client.call("config", fresh=True), "config")
            # Bad requests get an error reply and change nothing.
            bad = client.raw(b'{"id": 7, "cmd": \n', fresh=True)
            unknown = client.call("launch", fresh=True)
            if not bad["ok"] and not unknown["ok"]:
                report["bad_requests_answered"] += 2
        if steps % 100 == 0:
            proc_sample("step")
        now = time.monotonic() - t0
        if now >= next_fault_t:
            next_fault_t += a.fault_every
            kind = FAULTS[fault_index % len(FAULTS)]
            fault_index += 1
            before = s
            os.kill(a.emu_pid, signal.SIGUSR1)
            f = wait_for(f"the {kind} fault to latch", lambda s: s["state"] == "fault")
            time.sleep(0.5)
            held = status()
            entry = {
                "kind": kind,
                "t": now,
                "cause": f["safety"]["cause"],
                "expected_cause": EXPECTED_CAUSE[kind],
                "trip_cycle": f["safety"]["trip_cycle"],
                "trips_before": before["safety"]["trips"],
                "trips_after": f["safety"]["trips"],
                "closed_at_trip": f["loop"]["closed_cycles"],
                "closed_later": held["loop"]["closed_cycles"],
                "cycle_at_trip": f["cycle"],
                "cycle_later": held["cycle"],
                "state_later": held["state"],
                "reserved_bits_added": held["can"]["encoder_frames"]["reserved_bits"]
                - before["can"]["encoder_frames"]["reserved_bits"],
                "lost_frames_added": held["can"]["encoder_frames"]["lost_frames"]
                - before["can"]["encoder_frames"]["lost_frames"],
            }
            report["faults"].append(entry)
            # The operator's recovery: the drive's fault reset, then the daemon's once the
            # stage has come to rest (a category-0 stop leaves it coasting, and an enable holds
            # where it is: enabled at speed, the servo would brake it hard).
            os.kill(a.emu_pid, signal.SIGUSR2)
            rest = wait_for_rest()
            entry["coast_m"] = rest["motion"]["measured_position_m"] - \
                f["motion"]["measured_position_m"]
            r = client.call("clear-fault")
            if not r["ok"]:
                raise RuntimeError("clear-fault refused: " + r["error"])
            wait_for("the cleared loop to come up disabled", lambda s: s["state"] == "disabled")
            r = client.call("enable")
            if not r["ok"]:
                raise RuntimeError("enable refused: " + r["error"])
            wait_for("the enable", lambda s: s["state"] == "enabled")
            # The leak check's baseline: once every fault kind has tripped and recovered and a
            # move and a profile have played, every path of the soak has run once. Before
            # that, first uses still page in code (RssFile) and grow malloc's arenas (RssAnon).
            if not warm_sampled and fault_index >= len(FAULTS) and report["moves"] > 0 \
                    and report["profiles"] > 0:
                warm_sampled = True
                proc_sample("after every path ran once")
            continue
        if s["state"] == "enabled" and s["motion"]["state"] == "idle":
            if (report["moves"] + report["profiles"]) % 5 == 4:
                r = client.call("profile", {"file": a.profile})
                key = "profiles"
            else:
                r = client.call("move", {"to": rng.uniform(-a.limit, a.limit),
                                         "velocity": rng.uniform(0.05, 1.0)})
                key = "moves"
            if r["ok"]:
                report[key] += 1
            else:
                report["refused_motion"].append(r["error"])
        time.sleep(0.02)
    s = status()
    watch_theta(s)
    proc_sample("end")
    report["theta_range"] = theta_range
    report["steps"] = steps
    report["requests"] = client.requests
    report["error_replies"] = client.errors
    report["final_status"] = s
    with open(a.report, "w") as f:
        json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
