"""Checks the vcan daemon tests share (tests/vcan/test_daemon_*.sh), imported by their inline
Python: a list of findings printed as ok/FAIL lines, and the daemon's lockstep run against
`stagectl sim` on the same config, plant and profile."""


class Checks:
    def __init__(self):
        self.ok = True

    def __call__(self, what, cond, detail):
        print(("ok   " if cond else "FAIL ") + what + ": " + str(detail))
        self.ok = self.ok and cond


def agrees_with_sim(check, daemon, sim):
    """θ within 1 % and the first/last-ten-move errors within 10 % of the simulator's: the
    lockstep daemon runs the simulator's session (docs/vcan-harness.md); what remains is the
    θ-publication timing of a learning thread that is not paced."""
    for name in ("velocity", "acceleration", "jerk", "snap"):
        a, b = daemon["theta"][name], sim["theta"][name]
        if b == 0.0:
            check("theta." + name, a == 0.0, f"daemon {a} sim {b}")
        else:
            rel = abs(a - b) / abs(b)
            check("theta." + name, rel < 0.01, f"daemon {a:.6g} sim {b:.6g} rel {rel:.2%}")
    for window in ("first10", "last10"):
        for stat in ("rms_m", "peak_m"):
            a, b = daemon["error"][window][stat], sim["error"][window][stat]
            rel = abs(a - b) / abs(b)
            check(f"error.{window}.{stat}", rel < 0.10,
                  f"daemon {a:.4g} sim {b:.4g} rel {rel:.1%}")
