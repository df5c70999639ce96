#!/usr/bin/env python3
"""Prints the BOP box (x,y,w,h) of the most visible instance of an object in image 0 of a
BOP scene folder, and its ground-truth pose on stderr (used by the demo).

Usage: gt_box.py SCENE_DIR OBJ_ID
"""
import json
import sys
from pathlib import Path


def main():
    scene, obj = Path(sys.argv[1]), int(sys.argv[2])
    gt = json.loads((scene / "scene_gt.json").read_text())["0"]
    info = json.loads((scene / "scene_gt_info.json").read_text())["0"]
    ids = [k for k, g in enumerate(gt) if g["obj_id"] == obj]
    if not ids:
        sys.exit(f"gt_box: {scene}: no instance of object {obj} in image 0")
    i = max(ids, key=lambda k: info[k]["visib_fract"])
    g = gt[i]
    print(",".join(str(v) for v in info[i]["bbox_obj"]))
    r = " ".join(f"{v:.3f}" for v in g["cam_R_m2c"])
    t = " ".join(f"{v:.1f}" for v in g["cam_t_m2c"])
    print(f"ground truth of that instance: R {r}  t {t} mm (visib {info[i]['visib_fract']:.2f})", file=sys.stderr)


if __name__ == "__main__":
    main()
