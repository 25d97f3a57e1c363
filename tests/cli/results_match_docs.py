#!/usr/bin/env python3
"""Runs tools/results into a scratch folder and compares its tables with docs/results.md.

Usage: results_match_docs.py BUILD_DIR SOURCE_DIR SCRATCH_DIR

The simulator is deterministic (the baseline comparison holds its numbers to 1e-9 relative),
so a fresh run must print the committed figures. Numbers agree within 1e-3 relative: far above
the 1e-9 to which the simulation reproduces, far below any change a reader of the table would
notice, and one unit of the last digit of the 4-significant-digit columns (%.3e, %.4g) in the
worst case (mantissa 1.000), so that a value on a rounding boundary may print either way.
The real-time factor is wall-clock time and is not compared; every other cell is, and a case,
row or column missing on either side fails, as does a figure of docs/results.md that the
fresh run did not draw.
"""
import os
import re
import shutil
import subprocess
import sys

NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
FIGURE = re.compile(r"!\[[^]]*\]\(([^)]+)\)")
RELATIVE = 1e-3
NOT_COMPARED = {"real-time factor"}


def tables(text):
    """{case: {variant: {column: cell}}} and {case: θ* line} from a results.md."""
    out, optimal, case, header = {}, {}, None, None
    for line in text.splitlines():
        if line.startswith("## "):
            case, header = line[3:].strip(), None
            out[case] = {}
        elif case and line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if header is None:
                header = cells
            elif not all(set(c) <= set("-: ") for c in cells):
                out[case][cells[0]] = dict(zip(header[1:], cells[1:]))
        elif case and line.startswith("θ*"):
            optimal[case] = line
    return out, optimal


def agree(committed, fresh):
    a, b = NUMBER.findall(committed), NUMBER.findall(fresh)
    if NUMBER.sub("#", committed) != NUMBER.sub("#", fresh) or len(a) != len(b):
        return False
    return all(abs(float(x) - float(y)) <= RELATIVE * max(abs(float(x)), abs(float(y)))
               for x, y in zip(a, b))


def main():
    build, source, scratch = sys.argv[1:4]
    shutil.rmtree(scratch, ignore_errors=True)
    # tools/results runs under its own interpreter (the system one, where tools/setup installs
    # matplotlib), not necessarily this one.
    subprocess.run([os.path.join(source, "tools", "results"), "--build", build, "--out", scratch],
                   check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(source, "docs", "results.md")) as f:
        committed_text = f.read()
    with open(os.path.join(scratch, "results.md")) as f:
        fresh_text = f.read()
    committed, committed_opt = tables(committed_text)
    fresh, fresh_opt = tables(fresh_text)
    problems, compared = [], 0
    # The figures docs/results.md shows must have been drawn by the fresh run too.
    for figure in FIGURE.findall(committed_text):
        if figure not in FIGURE.findall(fresh_text) or not os.path.isfile(
                os.path.join(scratch, figure)):
            problems.append(f"figure {figure} not drawn by tools/results")
    if set(committed) != set(fresh):
        problems.append(f"cases differ: docs {sorted(committed)}, fresh {sorted(fresh)}")
    for case in sorted(set(committed) & set(fresh)):
        if set(committed[case]) != set(fresh[case]):
            problems.append(f"{case}: rows differ: docs {sorted(committed[case])}, "
                            f"fresh {sorted(fresh[case])}")
        for variant in sorted(set(committed[case]) & set(fresh[case])):
            c, r = committed[case][variant], fresh[case][variant]
            if set(c) != set(r):
                problems.append(f"{case} / {variant}: columns differ")
            for column in sorted((set(c) & set(r)) - NOT_COMPARED):
                compared += 1
                if not agree(c[column], r[column]):
                    problems.append(f"{case} / {variant} / {column}: docs/results.md has "
                                    f"'{c[column]}', tools/results gives '{r[column]}'")
        compared += 1
        if not agree(committed_opt.get(case, ""), fresh_opt.get(case, "")):
            problems.append(f"{case}: θ* line: docs '{committed_opt.get(case)}', "
                            f"fresh '{fresh_opt.get(case)}'")
    if compared < 20:
        problems.append(f"only {compared} cells compared: the tables were not found")
    for p in problems:
        print("FAIL:", p)
    print(f"results: {compared} cells compared, {len(problems)} problems "
          "(regenerate with tools/results --out docs)" if problems else
          f"results: {compared} cells compared, docs/results.md matches a fresh run")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
