#!/usr/bin/env python3
"""Accept-threshold analysis of a result score from `dcspose eval --json` reports.

Each report's `scored` list holds every estimate with its score and whether it was
matched to a ground-truth instance under the headline VSD setting (docs/evaluation.md).
For each threshold t an estimate is `ok` when score >= t; the script prints, per report,
the share of wrong poses among `ok` results and the share of correct poses called `ng`
at the thresholds given, and with --plot writes a precision-recall plot (precision = correct
among ok, recall = correct ok among all correct estimates) of every report.

    python scripts/score_pr.py tabletop=eval_tt.json pile=eval_pile.json \
        --thresholds 0.5,0.6,0.7 --plot docs/img/score_pr.png
"""

import argparse
import json
import sys


def load(path):
    with open(path) as f:
        rep = json.load(f)
    if "scored" not in rep:
        sys.exit(f"{path}: no 'scored' list (made by an older dcspose eval?)")
    return [(s["score"], bool(s["correct"])) for s in rep["scored"]]


def shares(items, t):
    ok = [c for s, c in items if s >= t]
    correct = sum(c for _, c in items)
    wrong_ok = sum(1 for c in ok if not c)
    correct_ng = sum(1 for s, c in items if c and s < t)
    return len(ok), wrong_ok, correct, correct_ng


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reports", nargs="+", help="LABEL=PATH of dcspose eval --json files")
    ap.add_argument("--thresholds", default="0.5,0.6,0.7,0.8")
    ap.add_argument("--plot", help="write the precision-recall plot (PNG) here")
    a = ap.parse_args()
    pairs = [r.split("=", 1) if "=" in r else (r, r) for r in a.reports]
    ths = [float(x) for x in a.thresholds.split(",")]
    print("| set | threshold | ok | wrong among ok | correct | correct called ng |")
    print("|---|---:|---:|---:|---:|---:|")
    curves = []
    for label, path in pairs:
        items = load(path)
        for t in ths:
            n_ok, w, c, cng = shares(items, t)
            wp = f"{100 * w / n_ok:.1f} %" if n_ok else "-"
            cp = f"{100 * cng / c:.1f} %" if c else "-"
            print(f"| {label} | {t:.2f} | {n_ok} | {w} ({wp}) | {c} | {cng} ({cp}) |")
        pts = []
        for t in sorted({s for s, _ in items}):
            n_ok, w, c, cng = shares(items, t)
            if n_ok and c:
                pts.append(((c - cng) / c, (n_ok - w) / n_ok, t))
        curves.append((label, pts))
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 4.2), dpi=120)
        for label, pts in curves:
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], label=label)
        ax.set_xlabel("recall (correct poses called ok / correct poses)")
        ax.set_ylabel("precision (correct among ok)")
        ax.set_xlim(0, 1.01)
        ax.set_ylim(0, 1.01)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left")
        ax.set_title("result score as an accept threshold")
        fig.tight_layout()
        fig.savefig(a.plot)
        print(f"wrote {a.plot}")


if __name__ == "__main__":
    main()
