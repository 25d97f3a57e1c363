#!/usr/bin/env python3
"""The wafer-stage result with the friction and ripple bases, measured with `stagectl sim` and
asserted against the plant file (docs/results.md, "wafer-stage, friction and ripple bases").

Usage: wafer_stage_bases.py BUILD_DIR SOURCE_DIR

Two plants, each with every effect of the repo's wafer stage (Coulomb and viscous friction,
force-constant ripple, one sample of actuator delay, 1 nm noise, 0.1 nm encoder), learning from
θ = 0 with velocity, acceleration, jerk, coulomb, ripple_sin1 and ripple_cos1:
  * config/plant/wafer-stage.yaml with config/wafer-stage-bases.yaml;
  * tests/data/wafer-stage-b/plant.yaml, which no other test uses (other masses, mount,
    friction, ripple amplitude, period and phase), with its config.yaml.
Per plant, four runs of the same 252-move profile: the default feedforward (mass only, no
learning), θ fixed at θ* (every basis at its plant-model optimum: the floor), and learning with
each estimator. The settling figure is the median peak-to-peak error in [5, 15] ms after each of
the last 100 moves (van Keulen, Kleefstra, Beerens, eq. (24)).

What is asserted, from the plant files, not from a previous run, for both estimators:
  * both plants: settle p2p at most 10 % of the default feedforward's;
  * the repo's plant:
      - with the bases at θ*, at most 2 % of the default (the floor, "about −99 %");
      - the learned coulomb θ within 5 % of the plant's coulomb_friction;
      - the learned ripple, amplitude hypot(θs, θc) within 10 % of force_ripple.amplitude and
        phase atan2(−θc, −θs) within 0.1 rad of force_ripple.phase (a sin(θ + φ) is cancelled
        by θs = −a cos φ, θc = −a sin φ: docs/plant.md, "Force ripple and cogging");
      - θa within 5 % of θa*.
`window` reaches them because its update is normalised by the mean window Gram, not by each
window's own (docs/learning.md, 4.1 "The normalisation"): normalised per window it ended at
+440 % and +324 % of the default. The eight runs take about 20 s of CPU, two at a time.
"""
import concurrent.futures
import json
import math
import os
import subprocess
import sys

PROFILE = "config/profiles/wafer-stage.yaml"
PLANTS = {
    "wafer-stage": ("config/wafer-stage-bases.yaml", "config/plant/wafer-stage.yaml"),
    "wafer-stage-b": ("tests/data/wafer-stage-b/config.yaml",
                      "tests/data/wafer-stage-b/plant.yaml"),
}
VARIANTS = {
    "default": ["--no-learning"],
    "theta*": ["--theta-optimal"],
    "lowpass": ["--estimator", "lowpass"],
    "window": ["--estimator", "window"],
}
LEARNED_LIMIT = 0.10   # learned p2p / default p2p
FLOOR_LIMIT = 0.02     # θ* p2p / default p2p
COULOMB_TOLERANCE = 0.05
RIPPLE_AMPLITUDE_TOLERANCE = 0.10
RIPPLE_PHASE_TOLERANCE = 0.1  # rad
THETA_A_TOLERANCE = 0.05
ASSERTED = ("lowpass", "window")


def plant_value(path, *keys, default=0.0):
    """A number of the plant file (absent: its schema default, 0 for the keys read here)."""
    import yaml  # python3-yaml, installed by tools/setup
    with open(path) as f:
        node = yaml.safe_load(f)
    for key in keys:
        if not isinstance(node, dict) or key not in node:
            return default
        node = node[key]
    return float(node)


def run(build, source, config, plant, extra):
    cmd = [os.path.join(build, "stagectl"), "sim", "--config", config, "--plant", plant,
           "--profile", PROFILE, "--json"] + extra
    done = subprocess.run(cmd, cwd=source, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}:\n{done.stderr}")
    return json.loads(done.stdout)


def main():
    build, source = sys.argv[1:3]
    jobs = {}
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        for case, (config, plant) in PLANTS.items():
            for variant, extra in VARIANTS.items():
                jobs[(case, variant)] = pool.submit(run, build, source, config, plant, extra)
    results = {key: job.result() for key, job in jobs.items()}

    problems = []

    def check(ok, message):
        print(("ok    " if ok else "FAIL  ") + message)
        if not ok:
            problems.append(message)

    def check_or_print(estimator, ok, message):
        if estimator in ASSERTED:
            check(ok, message)
        else:
            print(("      " if ok else "(not) ") + message + " (printed, not asserted)")

    for case, (config, plant) in PLANTS.items():
        plant_path = os.path.join(source, plant)
        default = results[(case, "default")]["settle"]["p2p_last100_m"]
        print(f"{case}: settle p2p, median of the last 100 moves")
        for variant in VARIANTS:
            r = results[(case, variant)]
            p2p = r["settle"]["p2p_last100_m"]
            theta = ", ".join(f"{k}={v:.4g}" for k, v in r["theta"].items() if v != 0.0)
            print(f"  {variant:8s} {p2p:.3e} m  {100.0 * (p2p / default - 1.0):+6.1f} %  {theta}")
        for estimator in ("lowpass", "window"):
            p2p = results[(case, estimator)]["settle"]["p2p_last100_m"]
            check_or_print(estimator, p2p <= LEARNED_LIMIT * default,
                           f"{case} {estimator}: p2p {p2p:.3e} <= {LEARNED_LIMIT:g} x default "
                           f"{default:.3e}")
        if case != "wafer-stage":
            continue
        floor = results[(case, "theta*")]["settle"]["p2p_last100_m"]
        check(floor <= FLOOR_LIMIT * default,
              f"{case} theta*: p2p {floor:.3e} <= {FLOOR_LIMIT:g} x default {default:.3e}")
        coulomb = plant_value(plant_path, "coulomb_friction")
        amplitude = plant_value(plant_path, "force_ripple", "amplitude")
        phase = plant_value(plant_path, "force_ripple", "phase")
        for estimator in ("lowpass", "window"):
            r = results[(case, estimator)]
            theta = r["theta"]
            learned_amplitude = math.hypot(theta["ripple_sin1"], theta["ripple_cos1"])
            learned_phase = math.atan2(-theta["ripple_cos1"], -theta["ripple_sin1"])
            phase_error = math.remainder(learned_phase - phase, 2.0 * math.pi)
            theta_a, star_a = theta["acceleration"], r["theta_optimal"]["acceleration"]
            for ok, message in [
                (abs(theta["coulomb"] - coulomb) <= COULOMB_TOLERANCE * coulomb,
                 f"{case} {estimator}: coulomb {theta['coulomb']:.4g} N within "
                 f"{COULOMB_TOLERANCE:.0%} of {coulomb:g} N"),
                (abs(learned_amplitude - amplitude) <= RIPPLE_AMPLITUDE_TOLERANCE * amplitude,
                 f"{case} {estimator}: ripple amplitude {learned_amplitude:.4g} within "
                 f"{RIPPLE_AMPLITUDE_TOLERANCE:.0%} of {amplitude:g}"),
                (abs(phase_error) <= RIPPLE_PHASE_TOLERANCE,
                 f"{case} {estimator}: ripple phase {learned_phase:.4g} rad within "
                 f"{RIPPLE_PHASE_TOLERANCE:g} rad of {phase:g}"),
                (abs(theta_a - star_a) <= THETA_A_TOLERANCE * abs(star_a),
                 f"{case} {estimator}: theta_a {theta_a:.4g} within {THETA_A_TOLERANCE:.0%} of "
                 f"theta_a* {star_a:.4g}"),
            ]:
                check_or_print(estimator, ok, message)
    print(f"wafer-stage bases: {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
