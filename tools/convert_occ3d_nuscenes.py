#!/usr/bin/env python3
"""Occ3D-nuScenes -> cvtocc dataset manifest.

    python3 tools/convert_occ3d_nuscenes.py --occ-root Occ3D-nuScenes/trainval --out data/nuscenes

Reads OCC_ROOT/annotations.json (Occ3D's format, spec Appendix A) and writes OUT/manifest.json whose paths
point (relatively) at the images and gts/<scene>/<token>/labels.npz under OCC_ROOT; nothing is copied.

Decisions: cameras in nuScenes' order CAM_FRONT, CAM_FRONT_RIGHT, CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT,
CAM_BACK_RIGHT (named from each image's folder); a scene's key-frames in timestamp order; the frame pose is
the key-frame ego_pose; each camera's sensor2ego is taken relative to the key-frame's ego frame,
inv(ego2global_key) · ego2global_at_camera_time · camera2ego, which is what the official pipeline's
lidar2img · ego2lidar amounts to (spec §1.8). Timestamps are microseconds.
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from occ3d_common import (ConversionError, run_converter, NUSCENES_CLASSES, flat, from_translation_quaternion,  # noqa: E402
                          image_size, matmul, new_manifest, relative, rigid_inverse, write_manifest)

CAMERAS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]


def pose(d, where):
    try:
        return from_translation_quaternion(d["translation"], d["rotation"])
    except (KeyError, TypeError, ValueError):
        raise ConversionError(f"{where}: expected translation [3] and rotation (w, x, y, z) [4]")


def camera_name(img_path, where):
    parts = img_path.replace("\\", "/").split("/")
    for c in CAMERAS:
        if c in parts:
            return c
    raise ConversionError(f"{where}: cannot tell the camera from image path '{img_path}'")


def convert(occ_root, out_dir, splits=("train", "val")):
    ann_path = os.path.join(occ_root, "annotations.json")
    try:
        with open(ann_path) as f:
            ann = json.load(f)
    except FileNotFoundError:
        raise ConversionError(f"{ann_path}: not found")
    except json.JSONDecodeError as e:
        raise ConversionError(f"{ann_path}: not valid JSON: {e}")
    manifest = new_manifest("occ3d-nuscenes", "occ3d-nuscenes", NUSCENES_CLASSES, CAMERAS)
    infos = ann.get("scene_infos")
    if not isinstance(infos, dict):
        raise ConversionError(f"{ann_path}: expected a 'scene_infos' mapping")
    for split in splits:
        key = f"{split}_split"
        if key not in ann:
            raise ConversionError(f"{ann_path}: no '{key}' list")
        for scene_name in ann[key]:
            if scene_name not in infos:
                raise ConversionError(f"{ann_path}: scene {scene_name} of {key} has no scene_infos entry")
            frames = []
            for token, fr in infos[scene_name].items():
                where = f"{ann_path}: {scene_name}/{token}"
                try:
                    ts = int(fr["timestamp"])
                except (KeyError, ValueError, TypeError):
                    raise ConversionError(f"{where}: expected an integer timestamp")
                ego2global = pose(fr.get("ego_pose", {}), where + " ego_pose")
                global2ego = rigid_inverse(ego2global)
                cams = {}
                for cam_token, c in fr.get("camera_sensor", {}).items():
                    cw = f"{where} camera {cam_token}"
                    try:
                        img = c["img_path"]
                        k = c["intrinsic"]
                    except (KeyError, TypeError):
                        raise ConversionError(f"{cw}: expected img_path and intrinsic")
                    name = camera_name(img, cw)
                    cam2ego = pose(c.get("extrinsic", {}), cw + " extrinsic")
                    ego2global_cam = pose(c["ego_pose"], cw + " ego_pose") if "ego_pose" in c else ego2global
                    sensor2ego = matmul(global2ego, matmul(ego2global_cam, cam2ego))
                    image = os.path.normpath(os.path.join(occ_root, img))
                    w, h = image_size(image)
                    cams[name] = {"image": relative(image, out_dir), "intrinsics": flat(k),
                                  "sensor2ego": flat(sensor2ego), "image_size": [w, h]}
                missing = [c for c in CAMERAS if c not in cams]
                if missing:
                    raise ConversionError(f"{where}: missing cameras {', '.join(missing)}")
                gt = fr.get("gt_path")
                if not gt:
                    raise ConversionError(f"{where}: no gt_path")
                label = os.path.normpath(os.path.join(occ_root, gt))
                if not os.path.exists(label):
                    raise ConversionError(f"{label}: label file not found ({scene_name}/{token})")
                frames.append({"timestamp": ts, "ego2global": flat(ego2global), "label": relative(label, out_dir),
                               "cameras": [cams[c] for c in CAMERAS]})
            frames.sort(key=lambda f: f["timestamp"])
            for i, f in enumerate(frames):
                f["index"] = i
            manifest["scenes"].append({"name": scene_name, "split": split,
                                       "frames": [{"index": f["index"], **{k: v for k, v in f.items() if k != "index"}}
                                                  for f in frames]})
    write_manifest(out_dir, manifest)
    return manifest


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--occ-root", required=True, help="folder holding annotations.json, imgs/ and gts/")
    p.add_argument("--out", required=True, help="dataset folder to write manifest.json into")
    p.add_argument("--splits", default="train,val", help="comma-separated subset of train,val (default: both)")
    a = p.parse_args()
    splits = [s for s in a.splits.split(",") if s]
    return run_converter("convert_occ3d_nuscenes", lambda: convert(a.occ_root, a.out, splits), a.out)


if __name__ == "__main__":
    sys.exit(main())
