#!/usr/bin/env python3
"""The find-in-clutter summary of `scripts/eval_clutter.sh run` rows (issue 18's table).

    python scripts/clutter_table.py --rows WORK/rows --set t34 TAG [TAG ...]

For each TAG it reads WORK/rows/TAG_SET_<row>.{csv,json} (`dcspose estimate` results and
`dcspose eval --json` reports) and prints one column of the table in docs/results.md:
recall (VSD, all instances), `ok` results and the wrong among them, correct poses
called `ng`, images with an `ok` and whether each image's best `ok` is right (a bin's
first pick), and, on the sets where no configured part is (empty, not configured,
T-LESS, real frames), the images with an `ok`; then, per part, the instances found of
the valid ones in each detection and ground-truth-box row. `ok` is a calibrated
confidence of at least --accept (0.7: the daemon's `accept = "calibrated"`,
docs/calibration.md).
"""

import argparse
import csv
import json
import os
import sys


def scored(path):
    with open(path) as f:
        rep = json.load(f)
    return rep, rep["scored"]


def detect_cells(path, accept):
    """recall; ok, wrong; correct called ng; images with an ok; best ok right."""
    rep, items = scored(path)
    ok = [s for s in items if s["score"] >= accept]
    wrong = sum(1 for s in ok if not s["correct"])
    correct = [s for s in items if s["correct"]]
    ng = sum(1 for s in correct if s["score"] < accept)
    best = {}
    for s in ok:
        k = (s["scene_id"], s["im_id"])
        if k not in best or s["score"] > best[k]["score"]:
            best[k] = s
    right = sum(1 for s in best.values() if s["correct"])
    share = f"{100 * ng / len(correct):.1f} %" if correct else "-"
    return [
        f"{rep['instances']}; {rep['instance_vsd_recall']:.3f}",
        f"{len(ok)}, {wrong}; {ng} of {len(correct)} ({share})",
        f"{len(best)}; {right}",
    ]


def images_with_ok(path, accept):
    seen = set()
    with open(path) as f:
        for row in csv.DictReader(f):
            if float(row["score"]) >= accept:
                seen.add((row["scene_id"], row["im_id"]))
    return len(seen)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", required=True)
    ap.add_argument("--set", required=True, help="the sets' name (e.g. t34)")
    ap.add_argument("--accept", type=float, default=0.7)
    ap.add_argument("tags", nargs="+")
    a = ap.parse_args()

    def path(tag, row, ext):
        p = os.path.join(a.rows, f"{tag}_{a.set}_{row}.{ext}")
        if not os.path.exists(p):
            sys.exit(f"clutter_table: {p} is missing (run scripts/eval_clutter.sh run first)")
        return p

    lines = [
        ("tabletop: instances; recall", lambda t: detect_cells(path(t, "tabletop", "json"), a.accept)[0]),
        ("tabletop: `ok`, wrong; correct called `ng`", lambda t: detect_cells(path(t, "tabletop", "json"), a.accept)[1]),
        ("tabletop: images with an `ok`; best `ok` right", lambda t: detect_cells(path(t, "tabletop", "json"), a.accept)[2]),
        ("pile: instances; recall", lambda t: detect_cells(path(t, "pile", "json"), a.accept)[0]),
        ("pile: `ok`, wrong; correct called `ng`", lambda t: detect_cells(path(t, "pile", "json"), a.accept)[1]),
        ("pile: images with an `ok`; first pick right", lambda t: detect_cells(path(t, "pile", "json"), a.accept)[2]),
        ("taught tray: instances; recall", lambda t: detect_cells(path(t, "tray", "json"), a.accept)[0]),
        ("taught tray: `ok`, wrong; correct called `ng`", lambda t: detect_cells(path(t, "tray", "json"), a.accept)[1]),
        ("taught tray: images with an `ok`; first pick right", lambda t: detect_cells(path(t, "tray", "json"), a.accept)[2]),
        ("empty, plane / taught tray: images with an `ok`", lambda t: f"{images_with_ok(path(t, 'empty', 'csv'), a.accept)} / {images_with_ok(path(t, 'emptytray', 'csv'), a.accept)}"),
        ("parts not configured; T-LESS parts: images with an `ok`", lambda t: f"{images_with_ok(path(t, 'other', 'csv'), a.accept)}; {images_with_ok(path(t, 'tless', 'csv'), a.accept)}"),
        ("real frames (5): tool defaults; daemon config", lambda t: f"{images_with_ok(path(t, 'real', 'csv'), a.accept)}; {images_with_ok(path(t, 'realcfg', 'csv'), a.accept)}"),
        ("ground-truth boxes: tabletop; pile", lambda t: "{:.3f}; {:.3f}".format(scored(path(t, "gt_tabletop", "json"))[0]["instance_vsd_recall"], scored(path(t, "gt_pile", "json"))[0]["instance_vsd_recall"])),
    ]
    print(f"| {a.set} | " + " | ".join(a.tags) + " |")
    print("|---|" + "---|" * len(a.tags))
    for label, cell in lines:
        print(f"| {label} | " + " | ".join(cell(t) for t in a.tags) + " |")
    # Per part: instances found (VSD, any score) of the valid ones, each row and TAG.
    print()
    for t in a.tags:
        for row in ("tabletop", "pile", "gt_tabletop", "gt_pile"):
            rep, _ = scored(path(t, row, "json"))
            parts = " ".join(
                f"{o['obj_id']}:{round(o['vsd_recall'] * o['instances'])}/{o['instances']}"
                for o in rep["objects"]
            )
            print(f"{t} {row}, per part found/instances: {parts}")


if __name__ == "__main__":
    main()
