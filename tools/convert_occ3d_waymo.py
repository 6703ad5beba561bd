#!/usr/bin/env python3
"""Occ3D-Waymo -> cvtocc dataset manifest.

Reads the authors' info and pose files and writes OUT/manifest.json whose paths point (relatively) at the
original images and label files; nothing is copied.

    python3 tools/convert_occ3d_waymo.py --occ-root waymo_occV2 --data-root waymo/kitti_format --out data/waymo

Inputs (spec §1.1-1.4):
  OCC_ROOT/waymo_infos_{train,val}.pkl   mmdet3d info lists: info['image']['image_idx'] (prefix·10^6 +
                                         scene·1000 + frame) and info['image']['image_path'] (FRONT image,
                                         relative to DATA_ROOT)
  OCC_ROOT/cam_infos.pkl, cam_infos_vali.pkl
                                         pose[scene][frame][cam] = {'intrinsics', 'sensor2ego', 'ego2global'}
  OCC_ROOT/voxel04/{training,validation}/SSS/FFF_04.npz
  DATA_ROOT/training/image_{0..4}/*.png

Decisions (as the official loader): views in the order FRONT, FRONT_LEFT, SIDE_LEFT, FRONT_RIGHT, SIDE_RIGHT,
so pose index v reads image_k with k = (0, 1, 3, 2, 4)[v]; the frame pose is camera 0's ego2global; the
intrinsics are the 4x4 "sensor2img" matrices as given. Scene names are the official scene tokens
(prefix·1000 + scene, e.g. "1023" for validation scene 23). Infos carry no timestamps: frames are stamped
at 10 Hz (frame · 100 ms) unless an info has a 'timestamp'.
"""
import argparse
import os
import pickle
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from occ3d_common import (ConversionError, run_converter, WAYMO_CLASSES, flat, image_size, new_manifest, relative,  # noqa: E402
                          write_manifest)

CAMERAS = ["FRONT", "FRONT_LEFT", "SIDE_LEFT", "FRONT_RIGHT", "SIDE_RIGHT"]
IMAGE_FOLDER_OF_VIEW = [0, 1, 3, 2, 4]  # the official "pose idx mismatches image file" fix


def load_pickle(path):
    try:
        with open(path, "rb") as f:
            return pickle.load(f)
    except FileNotFoundError:
        raise ConversionError(f"{path}: not found")
    except Exception as e:  # a damaged pickle raises many kinds of errors
        raise ConversionError(f"{path}: cannot unpickle: {e}")


def convert(occ_root, data_root, out_dir, splits=("train", "val")):
    manifest = new_manifest("occ3d-waymo", "occ3d-waymo", WAYMO_CLASSES, CAMERAS)
    sources = {"train": ("waymo_infos_train.pkl", "cam_infos.pkl", "training"),
               "val": ("waymo_infos_val.pkl", "cam_infos_vali.pkl", "validation")}
    for split in splits:
        info_name, pose_name, label_folder = sources[split]
        info_path = os.path.join(occ_root, info_name)
        pose_path = os.path.join(occ_root, pose_name)
        infos = load_pickle(info_path)
        poses = load_pickle(pose_path)
        if isinstance(infos, dict) and "infos" in infos:
            infos = infos["infos"]
        scenes = {}
        order = []
        for n, info in enumerate(infos):
            where = f"{info_path}: info {n}"
            try:
                sample_idx = int(info["image"]["image_idx"])
                front = info["image"]["image_path"]
            except (KeyError, TypeError):
                raise ConversionError(f"{where}: expected info['image']['image_idx'] and ['image_path']")
            prefix, rest = divmod(sample_idx, 1000000)
            scene, frame = divmod(rest, 1000)
            try:
                views = poses[scene][frame]
            except (KeyError, IndexError, TypeError):
                raise ConversionError(f"{pose_path}: no pose for scene {scene} frame {frame} (sample {sample_idx})")
            if len(views) < len(CAMERAS):
                raise ConversionError(f"{pose_path}: scene {scene} frame {frame}: expected 5 cameras")
            if "image_0" not in front:
                raise ConversionError(f"{where}: image_path '{front}' does not name image_0")
            cams = []
            for v, k in enumerate(IMAGE_FOLDER_OF_VIEW):
                image = os.path.join(data_root, front.replace("image_0", f"image_{k}"))
                w, h = image_size(image)
                try:
                    intr, s2e = views[v]["intrinsics"], views[v]["sensor2ego"]
                except (KeyError, TypeError):
                    raise ConversionError(f"{pose_path}: scene {scene} frame {frame} camera {v}: expected "
                                          "'intrinsics' and 'sensor2ego'")
                cams.append({"image": relative(image, out_dir), "intrinsics": flat(intr), "sensor2ego": flat(s2e),
                             "image_size": [w, h]})
            label = os.path.join(occ_root, "voxel04", label_folder, f"{scene:03d}", f"{frame:03d}_04.npz")
            if not os.path.exists(label):
                raise ConversionError(f"{label}: label file not found (scene {scene} frame {frame})")
            name = f"{prefix}{scene:03d}"
            if name not in scenes:
                scenes[name] = {"name": name, "split": split, "frames": []}
                order.append(name)
            timestamp = int(info.get("timestamp", frame * 100000)) if isinstance(info, dict) else frame * 100000
            scenes[name]["frames"].append({"index": frame, "timestamp": timestamp,
                                           "ego2global": flat(views[0]["ego2global"]),
                                           "label": relative(label, out_dir), "cameras": cams})
        for name in order:
            scenes[name]["frames"].sort(key=lambda f: f["index"])
            manifest["scenes"].append(scenes[name])
    write_manifest(out_dir, manifest)
    return manifest


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--occ-root", required=True, help="folder with the info/pose pickles and voxel04/")
    p.add_argument("--data-root", required=True, help="the kitti_format folder holding training/image_*/")
    p.add_argument("--out", required=True, help="dataset folder to write manifest.json into")
    p.add_argument("--splits", default="train,val", help="comma-separated subset of train,val (default: both)")
    a = p.parse_args()
    splits = [s for s in a.splits.split(",") if s]
    return run_converter("convert_occ3d_waymo", lambda: convert(a.occ_root, a.data_root, a.out, splits), a.out)


if __name__ == "__main__":
    sys.exit(main())
