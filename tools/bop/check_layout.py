#!/usr/bin/env python3
"""Checks that a folder is a BOP dataset the BOP toolkit can read, the way its loaders
(bop_toolkit_lib inout.load_json/load_scene_camera/load_scene_gt/load_ply and the path
templates of dataset_params) read it; optionally also a results CSV (load_bop_results and
check_bop_results). numpy and Pillow only. Exit status 0 when everything passes; every
problem is printed with the file it concerns.

Usage: check_layout.py DATASET [--split test] [--results CSV]
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

PLY_TYPES = {"float", "double", "int", "uchar", "float32", "uint8", "int32"}  # inout.load_ply
problems = []


def bad(path, msg):
    problems.append(f"{path}: {msg}")


def load_json(path, keys_to_int=False):
    def conv(x):
        return {int(k) if k.lstrip("-").isdigit() else k: v for k, v in x.items()}

    with open(path) as f:
        return json.load(f, object_hook=conv if keys_to_int else None)


def check_ply(path):
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            return bad(path, "does not start with 'ply'")
        n_vert = n_face = None
        while True:
            line = f.readline().decode("ascii", "replace").strip()
            if not line:
                return bad(path, "header ends before end_header")
            if line == "end_header":
                break
            e = line.split()
            if e[0] == "format" and e[1] not in ("ascii", "binary_little_endian"):
                bad(path, f"format {e[1]} is not read by the BOP toolkit")
            elif e[0] == "element" and e[1] == "vertex":
                n_vert = int(e[2])
            elif e[0] == "element" and e[1] == "face":
                n_face = int(e[2])
            elif e[0] == "property" and e[1] == "list":
                if e[-1] not in ("vertex_indices", "vertex_index") or e[2] not in PLY_TYPES or e[3] not in PLY_TYPES:
                    bad(path, f"face list '{line}' not understood by inout.load_ply")
            elif e[0] == "property" and e[1] not in PLY_TYPES:
                bad(path, f"property type {e[1]} not understood by inout.load_ply")
        if not n_vert or not n_face:
            bad(path, "needs vertex and face elements")


def check_models(root):
    models = root / "models"
    info_path = models / "models_info.json"
    if not info_path.is_file():
        return bad(info_path, "missing"), {}
    info = load_json(info_path, keys_to_int=True)
    for obj_id, e in info.items():
        for key in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"):
            if not isinstance(e.get(key), (int, float)):
                bad(info_path, f"object {obj_id}: {key} missing or not a number")
        ply = models / f"obj_{obj_id:06d}.ply"
        if not ply.is_file():
            bad(ply, "missing (listed in models_info.json)")
        else:
            check_ply(ply)
    return info


def check_scene(scene, info):
    cam = load_json(scene / "scene_camera.json", keys_to_int=True)
    gt = load_json(scene / "scene_gt.json", keys_to_int=True)
    gt_info = load_json(scene / "scene_gt_info.json", keys_to_int=True)
    if set(cam) != set(gt) or set(gt) != set(gt_info):
        bad(scene, "scene_camera, scene_gt and scene_gt_info list different image ids")
    for im_id, c in cam.items():
        K = np.array(c["cam_K"], np.float64).reshape((3, 3))
        if K[2, 2] != 1.0 or float(c["depth_scale"]) <= 0:
            bad(scene / "scene_camera.json", f"image {im_id}: bad cam_K or depth_scale")
        rgb = scene / "rgb" / f"{im_id:06d}.png"
        depth = scene / "depth" / f"{im_id:06d}.png"
        if not rgb.is_file() or not depth.is_file():
            bad(scene, f"image {im_id}: rgb/ or depth/ file missing")
            continue
        im = Image.open(rgb)
        d = np.asarray(Image.open(depth))
        if im.mode != "RGB":
            bad(rgb, f"mode {im.mode}, expected RGB")
        if d.dtype != np.uint16 or d.shape != (im.height, im.width):
            bad(depth, f"dtype {d.dtype} shape {d.shape}: expected uint16 {im.height}x{im.width}")
        for gt_id, (g, gi) in enumerate(zip(gt.get(im_id, []), gt_info.get(im_id, []))):
            np.array(g["cam_R_m2c"], np.float64).reshape((3, 3))
            np.array(g["cam_t_m2c"], np.float64).reshape((3, 1))
            if g["obj_id"] not in info:
                bad(scene / "scene_gt.json", f"image {im_id}: obj_id {g['obj_id']} not in models_info.json")
            for key in ("bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib", "visib_fract"):
                if key not in gi:
                    bad(scene / "scene_gt_info.json", f"image {im_id} instance {gt_id}: {key} missing")
            for sub in ("mask", "mask_visib"):
                p = scene / sub / f"{im_id:06d}_{gt_id:06d}.png"
                if not p.is_file():
                    bad(p, "missing")
                    continue
                m = np.asarray(Image.open(p))
                if m.shape != (im.height, im.width) or not set(np.unique(m)) <= {0, 255}:
                    bad(p, "mask must be 0/255 at the image size")
                elif sub == "mask_visib" and int((m > 0).sum()) < gi.get("px_count_visib", 0):
                    bad(p, "fewer pixels than px_count_visib")
    return set((im_id, g["obj_id"]) for im_id, gs in gt.items() for g in gs)


def check_results(path):
    times = {}
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if n == 1 and "scene_id,im_id,obj_id,score,R,t,time" in line:
                continue
            e = line.split(",")
            if len(e) != 7:
                bad(path, f"line {n}: not 7 comma-separated elements")
                continue
            np.array(list(map(float, e[4].split())), np.float64).reshape((3, 3))
            np.array(list(map(float, e[5].split())), np.float64).reshape((3, 1))
            key = (int(e[0]), int(e[1]))
            if key in times and abs(times[key] - float(e[6])) > 0.001:
                bad(path, f"line {n}: time differs from other estimates of scene {key[0]} image {key[1]}")
            times.setdefault(key, float(e[6]))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--split", default="test")
    ap.add_argument("--results", type=Path)
    a = ap.parse_args()
    info = check_models(a.dataset)
    split = a.dataset / a.split
    scenes = sorted(p for p in split.glob("[0-9]" * 6) if p.is_dir())
    if not scenes:
        bad(split, "no scene folders")
    present = {}
    for s in scenes:
        try:
            present[int(s.name)] = check_scene(s, info)
        except (KeyError, ValueError, OSError) as e:
            bad(s, f"{type(e).__name__}: {e}")
    targets = a.dataset / "test_targets_bop19.json"
    if targets.is_file():
        for t in load_json(targets):
            if (t["im_id"], t["obj_id"]) not in present.get(t["scene_id"], set()):
                bad(targets, f"target {t} has no ground-truth instance")
    else:
        bad(targets, "missing")
    if a.results:
        check_results(a.results)
    for p in problems:
        print("problem:", p)
    n_img = sum(len(load_json(s / "scene_gt.json")) for s in scenes)
    print(f"check_layout: {len(scenes)} scenes, {n_img} images, {len(info)} models: "
          f"{'OK' if not problems else str(len(problems)) + ' problems'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
