#!/usr/bin/env python3
"""The papers' three-body case prints the rows it printed before the basis table.

Usage: three_body_unchanged.py BUILD_DIR SOURCE_DIR

Each row of tests/data/three-body-rows.md is rerun with `stagectl sim` and formatted by
tools/results' own table_row; every cell but the real-time factor (wall clock) must be the same
text, digit for digit. results_match_docs compares docs/results.md with a fresh run at 1e-3
relative, which lets the 4th digit drift, and docs/results.md is regenerated with whatever the
code prints; this test holds the numbers themselves.
"""
import importlib.machinery
import importlib.util
import os
import sys


def load_results(source):
    path = os.path.join(source, "tools", "results")
    loader = importlib.machinery.SourceFileLoader("stagectl_results", path)
    spec = importlib.util.spec_from_loader("stagectl_results", loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def cells(row):
    return [c.strip() for c in row.strip().strip("|").split("|")]


def main():
    build, source = sys.argv[1:3]
    results = load_results(source)
    with open(os.path.join(source, "tests", "data", "three-body-rows.md")) as f:
        lines = [l for l in f if l.startswith("|")]
    header = cells(lines[0])
    expected = [cells(l) for l in lines[2:]]
    variants = dict(results.VARIANTS)
    failures = 0
    for row in expected:
        name = row[0]
        fresh = cells(results.table_row(
            name, results.run_sim(build, "three-body", variants[name]),
            results.LEARNED["three-body"]))
        for column, want, got in zip(header, row, fresh):
            if column == "real-time factor":
                continue
            if want != got:
                print(f"three-body {name}, {column}: {got}, was {want}")
                failures += 1
        print(f"three-body {name}: {'unchanged' if failures == 0 else 'CHANGED'}")
    if len(expected) < 3:
        print("three-body-rows.md lost its rows")
        return 1
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
