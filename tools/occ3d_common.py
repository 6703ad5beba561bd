"""Shared pieces of the dataset converters (standard library + numpy only): image-size sniffing, rigid
transforms, and the cvtocc manifest writer. See docs/data.md for the manifest format."""
import json
import math
import os
import struct
import tempfile

MANIFEST_FORMAT = "cvtocc-dataset"
MANIFEST_VERSION = 1

WAYMO_CLASSES = ["GENERAL_OBJECT", "VEHICLE", "PEDESTRIAN", "SIGN", "BICYCLIST", "TRAFFIC_LIGHT", "POLE",
                 "CONSTRUCTION_CONE", "BICYCLE", "MOTORCYCLE", "BUILDING", "VEGETATION", "TREE_TRUNK", "ROAD",
                 "WALKABLE", "FREE"]
NUSCENES_CLASSES = ["others", "barrier", "bicycle", "bus", "car", "construction_vehicle", "motorcycle",
                    "pedestrian", "traffic_cone", "trailer", "truck", "driveable_surface", "other_flat", "sidewalk",
                    "terrain", "manmade", "vegetation", "free"]
OCC3D_GRID = {"point_cloud_range": [-40.0, -40.0, -1.0, 40.0, 40.0, 5.4], "voxel_size": [0.4, 0.4, 0.4]}


class ConversionError(Exception):
    """A problem with the input files; the message names the file."""


def image_size(path):
    """(width, height) of a PNG or JPEG file, read from its header."""
    try:
        with open(path, "rb") as f:
            head = f.read(32)
            if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
                w, h = struct.unpack(">II", head[16:24])
                return int(w), int(h)
            if head[:2] == b"\xff\xd8":
                f.seek(2)
                while True:
                    marker = f.read(2)
                    if len(marker) < 2 or marker[0] != 0xFF:
                        break
                    code = marker[1]
                    if code in (0xD8, 0x01) or 0xD0 <= code <= 0xD7:
                        continue
                    (length,) = struct.unpack(">H", f.read(2))
                    if code in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
                        _, h, w = struct.unpack(">BHH", f.read(5))
                        return int(w), int(h)
                    f.seek(length - 2, 1)
    except OSError as e:
        raise ConversionError(f"{path}: cannot read image: {e.strerror}")
    raise ConversionError(f"{path}: not a PNG or JPEG image (cannot read its size)")


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def rigid_inverse(m):
    r = [[m[j][i] for j in range(3)] for i in range(3)]
    t = [-sum(r[i][k] * m[k][3] for k in range(3)) for i in range(3)]
    return [r[0] + [t[0]], r[1] + [t[1]], r[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def from_translation_quaternion(t, q):
    """4x4 from a translation and a (w, x, y, z) quaternion (nuScenes convention)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0:
        raise ConversionError("zero quaternion")
    w, x, y, z = w / n, x / n, y / n, z / n
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), float(t[0])],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), float(t[1])],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), float(t[2])],
            [0.0, 0.0, 0.0, 1.0]]


def flat(m):
    """Row-major list of 16 (or 9) floats from a nested list or a numpy array."""
    rows = m.tolist() if hasattr(m, "tolist") else m
    return [float(v) for row in rows for v in row]


def relative(path, root):
    return os.path.relpath(os.path.abspath(path), os.path.abspath(root)).replace(os.sep, "/")


def write_manifest(out_dir, manifest):
    """Writes out_dir/manifest.json atomically."""
    os.makedirs(out_dir, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".manifest.", dir=out_dir)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(manifest, f, indent=1)
            f.write("\n")
        os.replace(tmp, os.path.join(out_dir, "manifest.json"))
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def new_manifest(dataset, label_format, classes, cameras):
    return {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "dataset": dataset,
            "label_format": label_format, "grid": dict(OCC3D_GRID), "classes": list(classes),
            "free_label": len(classes) - 1, "cameras": list(cameras), "scenes": []}


def run_converter(tool, run, out_dir):
    """Runs run() -> manifest, printing a one-line summary, or the ConversionError as one line; returns the
    exit code."""
    import sys
    try:
        m = run()
    except ConversionError as e:
        print(f"{tool}: error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {os.path.join(out_dir, 'manifest.json')}: {len(m['scenes'])} scenes, "
          f"{sum(len(s['frames']) for s in m['scenes'])} frames")
    return 0
