#!/usr/bin/env python3
"""Tests of tools/convert_occ3d_{waymo,nuscenes}.py on small inputs of the documented structure, ending with
`cvtocc inspect-data --check` on the manifests they write.

    python3 tests/tools/test_converters.py --cvtocc build/cvtocc
"""
import json
import os
import pickle
import struct
import subprocess
import sys
import tempfile
import unittest
import zlib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TOOLS = os.path.join(HERE, "..", "..", "tools")
sys.path.insert(0, TOOLS)
import convert_occ3d_nuscenes  # noqa: E402
import convert_occ3d_waymo  # noqa: E402
from occ3d_common import ConversionError, image_size  # noqa: E402

CVTOCC = None


def write_png(path, width, height, seed):
    """A small RGB PNG written with zlib only."""
    rows = b"".join(b"\x00" + bytes(((x * 7 + y * 3 + seed) % 256) for x in range(width * 3)) for y in range(height))
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def waymo_labels(path):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    label = np.full((200, 200, 16), 23, np.uint8)
    label[:, :, 0] = 13
    mask = np.zeros((200, 200, 16), np.uint8)
    mask[100:, :, :] = 1
    np.savez_compressed(path, voxel_label=label, infov=mask, final_voxel_state=mask, origin_voxel_state=mask)


def yaw_pose(yaw, t):
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = t
    return m


def run_cvtocc(*args):
    return subprocess.run([CVTOCC, *args], capture_output=True, text=True)


class WaymoConverter(unittest.TestCase):
    def build(self, root):
        occ, kitti = os.path.join(root, "occ"), os.path.join(root, "kitti")
        os.makedirs(occ)
        optical = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)
        k = np.array([[50, 0, 48, 0], [0, 50, 32, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)
        for split, prefix, scenes, frames, folder in (("train", 0, 2, 3, "training"), ("val", 1, 1, 2, "validation")):
            infos, poses = [], {}
            for s in range(scenes):
                poses[s] = {}
                for f in range(frames):
                    idx = prefix * 1000000 + s * 1000 + f
                    infos.append({"image": {"image_idx": idx, "image_path": f"training/image_0/{idx:07d}.png"}})
                    views = []
                    for v in range(5):
                        ego2global = yaw_pose(0.1 * f, [10.0 * s + f, 0.0, 0.0])
                        if v == 4:
                            ego2global = yaw_pose(0.0, [999.0, 0.0, 0.0])  # must not be the frame pose
                        views.append({"intrinsics": k @ np.linalg.inv(optical),
                                      "sensor2ego": yaw_pose(v * 0.5, [1.0, 0.0, 1.6]) @ optical,
                                      "ego2global": ego2global})
                    poses[s][f] = views
                    for img in range(5):
                        write_png(os.path.join(kitti, "training", f"image_{img}", f"{idx:07d}.png"), 96,
                                  44 if img >= 3 else 64, img + f)
                    waymo_labels(os.path.join(occ, "voxel04", folder, f"{s:03d}", f"{f:03d}_04.npz"))
            with open(os.path.join(occ, f"waymo_infos_{split}.pkl"), "wb") as fh:
                pickle.dump(infos, fh)
            with open(os.path.join(occ, "cam_infos.pkl" if split == "train" else "cam_infos_vali.pkl"), "wb") as fh:
                pickle.dump(poses, fh)
        return occ, kitti

    def test_manifest_and_inspect(self):
        with tempfile.TemporaryDirectory() as root:
            occ, kitti = self.build(root)
            out = os.path.join(root, "dataset")
            m = convert_occ3d_waymo.convert(occ, kitti, out)
            self.assertEqual([s["name"] for s in m["scenes"]], ["0000", "0001", "1000"])
            self.assertEqual(m["cameras"], ["FRONT", "FRONT_LEFT", "SIDE_LEFT", "FRONT_RIGHT", "SIDE_RIGHT"])
            f = m["scenes"][1]["frames"][2]
            self.assertEqual(f["index"], 2)
            # Camera-order fix: view 2 (SIDE_LEFT) reads image_3, view 3 (FRONT_RIGHT) reads image_2.
            self.assertIn("/image_3/0001002.png", f["cameras"][2]["image"])
            self.assertIn("/image_2/0001002.png", f["cameras"][3]["image"])
            self.assertEqual(f["cameras"][2]["image_size"], [96, 44])
            self.assertEqual(f["cameras"][3]["image_size"], [96, 64])
            # The frame pose is camera 0's.
            self.assertAlmostEqual(f["ego2global"][3], 12.0)
            self.assertTrue(f["label"].endswith("voxel04/training/001/002_04.npz"))
            self.assertTrue(m["scenes"][2]["frames"][0]["label"].endswith("voxel04/validation/000/000_04.npz"))
            self.assertEqual(m["scenes"][2]["split"], "val")
            r = run_cvtocc("inspect-data", "--data", out, "--check")
            self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
            self.assertIn("split train: 2 scenes, 6 frames", r.stdout)
            self.assertIn("split val: 1 scenes, 2 frames", r.stdout)
            self.assertIn("SIDE_LEFT: 96x44 (8 frames)", r.stdout)
            self.assertIn("check: every referenced file is readable", r.stdout)

    def test_missing_inputs_are_named(self):
        with tempfile.TemporaryDirectory() as root:
            occ, kitti = self.build(root)
            os.remove(os.path.join(occ, "voxel04", "training", "001", "001_04.npz"))
            with self.assertRaisesRegex(ConversionError, "001_04.npz: label file not found"):
                convert_occ3d_waymo.convert(occ, kitti, os.path.join(root, "out"))
            self.assertFalse(os.path.exists(os.path.join(root, "out", "manifest.json")))
            r = subprocess.run([sys.executable, os.path.join(TOOLS, "convert_occ3d_waymo.py"), "--occ-root",
                                os.path.join(root, "nowhere"), "--data-root", kitti, "--out", root],
                               capture_output=True, text=True)
            self.assertEqual(r.returncode, 1)
            self.assertIn("waymo_infos_train.pkl: not found", r.stderr)


class NuscenesConverter(unittest.TestCase):
    def build(self, root):
        occ = os.path.join(root, "trainval")
        scene_infos = {}
        for scene, n in (("scene-0001", 3), ("scene-0002", 2)):
            frames = {}
            # Insert out of time order: the converter must sort by timestamp.
            for i in reversed(range(n)):
                token = f"{scene}-tok{i}"
                cams = {}
                for c, name in enumerate(convert_occ3d_nuscenes.CAMERAS):
                    rel = f"imgs/{name}/{token}.png"
                    write_png(os.path.join(occ, rel), 80, 45, c)
                    cam_pose = {"translation": [100.0 + i + (1.0 if c == 1 else 0.0), 0.0, 0.0],
                                "rotation": [1.0, 0.0, 0.0, 0.0]}
                    cams[f"camtok{c}"] = {"img_path": "./" + rel, "intrinsic": [[40, 0, 40], [0, 40, 22], [0, 0, 1]],
                                          "extrinsic": {"translation": [1.5, 0.0, 1.6],
                                                        "rotation": [0.5, -0.5, 0.5, -0.5]},
                                          "ego_pose": cam_pose}
                gt = f"gts/{scene}/{token}/labels.npz"
                os.makedirs(os.path.dirname(os.path.join(occ, gt)), exist_ok=True)
                sem = np.full((200, 200, 16), 17, np.uint8)
                sem[:, :, 0] = 11
                mask = np.ones((200, 200, 16), np.uint8)
                np.savez_compressed(os.path.join(occ, gt), semantics=sem, mask_lidar=mask, mask_camera=mask)
                frames[token] = {"timestamp": str(1000000 + 500000 * i), "camera_sensor": cams,
                                 "ego_pose": {"translation": [100.0 + i, 0.0, 0.0], "rotation": [1.0, 0.0, 0.0, 0.0]},
                                 "gt_path": gt, "prev": "", "next": ""}
            scene_infos[scene] = frames
        with open(os.path.join(occ, "annotations.json"), "w") as f:
            json.dump({"train_split": ["scene-0001"], "val_split": ["scene-0002"], "scene_infos": scene_infos}, f)
        return occ

    def test_manifest_and_inspect(self):
        with tempfile.TemporaryDirectory() as root:
            occ = self.build(root)
            out = os.path.join(root, "dataset")
            m = convert_occ3d_nuscenes.convert(occ, out)
            self.assertEqual(m["label_format"], "occ3d-nuscenes")
            self.assertEqual(m["free_label"], 17)
            s = m["scenes"][0]
            self.assertEqual([f["timestamp"] for f in s["frames"]], [1000000, 1500000, 2000000])
            self.assertEqual([f["index"] for f in s["frames"]], [0, 1, 2])
            self.assertIn("imgs/CAM_FRONT/scene-0001-tok0.png", s["frames"][0]["cameras"][0]["image"])
            front = s["frames"][0]["cameras"][0]["sensor2ego"]
            right = s["frames"][0]["cameras"][1]["sensor2ego"]
            self.assertAlmostEqual(front[3], 1.5)  # camera pose = key-frame pose: sensor2ego = extrinsic
            self.assertAlmostEqual(right[3], 2.5)  # camera taken 1 m further along x
            self.assertEqual(len(s["frames"][0]["cameras"][0]["intrinsics"]), 9)
            r = run_cvtocc("inspect-data", "--data", out, "--check", "--split", "val")
            self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
            self.assertIn("split val: 1 scenes, 2 frames", r.stdout)
            self.assertIn("driveable_surface", r.stdout)

    def test_bad_annotations(self):
        with tempfile.TemporaryDirectory() as root:
            occ = self.build(root)
            with open(os.path.join(occ, "annotations.json")) as f:
                ann = json.load(f)
            del ann["scene_infos"]["scene-0002"]["scene-0002-tok1"]["camera_sensor"]["camtok3"]
            with open(os.path.join(occ, "annotations.json"), "w") as f:
                json.dump(ann, f)
            with self.assertRaisesRegex(ConversionError, "scene-0002/scene-0002-tok1: missing cameras CAM_BACK"):
                convert_occ3d_nuscenes.convert(occ, os.path.join(root, "out"))


class ImageSize(unittest.TestCase):
    def test_png_and_jpeg_headers(self):
        with tempfile.TemporaryDirectory() as root:
            p = os.path.join(root, "a.png")
            write_png(p, 17, 9, 0)
            self.assertEqual(image_size(p), (17, 9))
            j = os.path.join(root, "b.jpg")
            app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00" + b"\x01\x01\x00\x00\x01\x00\x01\x00\x00"
            sof0 = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, 900, 1600, 1) + b"\x01\x11\x00"
            with open(j, "wb") as f:
                f.write(b"\xff\xd8" + app0 + sof0 + b"\xff\xd9")
            self.assertEqual(image_size(j), (1600, 900))
            bad = os.path.join(root, "c.jpg")
            with open(bad, "wb") as f:
                f.write(b"hello")
            with self.assertRaisesRegex(ConversionError, "c.jpg: not a PNG or JPEG"):
                image_size(bad)


if __name__ == "__main__":
    if "--cvtocc" in sys.argv:
        i = sys.argv.index("--cvtocc")
        CVTOCC = os.path.abspath(sys.argv[i + 1])
        del sys.argv[i:i + 2]
    if not CVTOCC:
        sys.exit("usage: test_converters.py --cvtocc PATH")
    unittest.main(verbosity=2)
