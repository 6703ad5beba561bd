#!/usr/bin/env python3
"""Converts an official CVT-Occ / BEVFormer PyTorch checkpoint (.pth) into .safetensors for cvtocc.

The tensor names stay the official state-dict keys (img_backbone.*, img_neck.*, pts_bbox_head.*), which are
cvtocc's parameter names, so `cvtocc` loads the result strictly. Uses torch (to unpickle the checkpoint) and
the standard library only; the safetensors file is written by hand (8-byte little-endian header length, JSON
header, raw little-endian data), atomically.

    python3 tools/pth_to_safetensors.py ckpt.pth weights.safetensors [--strip-prefix module.] [--drop can_bus_mlp.]
                                        [--float32]

Tensors keep their dtype unless --float32 casts the floating ones (float16, bfloat16, float64) to float32:
cvtocc refuses weights whose dtype differs from the model's rather than casting them silently.
"""
import argparse
import json
import os
import struct
import sys
import tempfile

import torch

DTYPES = {
    torch.float64: "F64", torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16",
    torch.int64: "I64", torch.int32: "I32", torch.int16: "I16", torch.int8: "I8", torch.uint8: "U8",
    torch.bool: "BOOL",
}


def fail(msg):
    print(f"pth_to_safetensors: error: {msg}", file=sys.stderr)
    sys.exit(1)


def load_state_dict(path):
    try:
        ckpt = torch.load(path, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - any unpickling problem is a bad input file
        fail(f"{path}: cannot read the checkpoint ({e})")
    if isinstance(ckpt, dict) and "state_dict" in ckpt and isinstance(ckpt["state_dict"], dict):
        ckpt = ckpt["state_dict"]
    if not isinstance(ckpt, dict):
        fail(f"{path}: expected a state dict or a dict with 'state_dict', got {type(ckpt).__name__}")
    return ckpt


def tensor_bytes(t):
    t = t.detach().contiguous().cpu()
    if t.dtype == torch.bfloat16:  # numpy has no bfloat16: reinterpret the raw bits
        return t.view(torch.int16).numpy().tobytes()
    return t.numpy().astype(t.numpy().dtype.newbyteorder("<"), copy=False).tobytes()


def write_safetensors(path, tensors, metadata):
    header = {"__metadata__": metadata}
    blobs, offset = [], 0
    for name, t in tensors:
        if t.dtype not in DTYPES:
            fail(f"tensor {name}: unsupported dtype {t.dtype}")
        data = tensor_bytes(t)
        header[name] = {"dtype": DTYPES[t.dtype], "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    head = json.dumps(header, separators=(",", ":")).encode()
    head += b" " * (-len(head) % 8)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".pth_to_safetensors.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(struct.pack("<Q", len(head)))
            f.write(head)
            for b in blobs:
                f.write(b)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="the .pth checkpoint")
    ap.add_argument("out", help="the .safetensors file to write")
    ap.add_argument("--strip-prefix", default="", help="remove this prefix from every key (e.g. 'module.'); default: none")
    ap.add_argument("--drop", action="append", default=[], help="drop keys starting with this (repeatable); default: none")
    ap.add_argument("--float32", action="store_true",
                    help="cast floating tensors (float16, bfloat16, float64) to float32, the dtype of cvtocc's models; "
                         "default: keep every dtype")
    args = ap.parse_args(argv)
    state = load_state_dict(args.checkpoint)
    tensors = []
    for key, value in state.items():
        if not torch.is_tensor(value):
            continue
        if args.strip_prefix and key.startswith(args.strip_prefix):
            key = key[len(args.strip_prefix):]
        if any(key.startswith(d) for d in args.drop):
            continue
        if args.float32 and value.is_floating_point():
            value = value.to(torch.float32)
        tensors.append((key, value))
    if not tensors:
        fail(f"{args.checkpoint}: no tensors in the state dict")
    write_safetensors(args.out, tensors, {"source": os.path.basename(args.checkpoint), "format": "pt"})
    print(f"pth_to_safetensors: {len(tensors)} tensors -> {args.out}")


if __name__ == "__main__":
    main()
