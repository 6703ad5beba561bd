#!/usr/bin/env python3
"""tools/pth_to_safetensors.py end to end: a checkpoint shaped like the tiny model's official state dict
(made with torch from `cvtocc inspect-model --json`) is converted and loaded strictly by `cvtocc run-module`;
the loaded weights alone determine the outputs, and an extra key is reported by name."""
import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import pth_to_safetensors  # noqa: E402

CONFIG = os.path.join(ROOT, "configs", "tiny", "bevformer_wotsa.yaml")


def read_safetensors(path):
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    out = {}
    for name, e in header.items():
        if name == "__metadata__":
            continue
        assert e["dtype"] == "F32", e
        a, b = e["data_offsets"]
        out[name] = torch.frombuffer(bytearray(data[a:b]), dtype=torch.float32).reshape(e["shape"])
    return out


def run(cmd, expect_ok=True):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if expect_ok and p.returncode != 0:
        sys.exit(f"FAIL: {' '.join(cmd)}\n{p.stdout}\n{p.stderr}")
    return p


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cvtocc", required=True)
    args = ap.parse_args()
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        summary = os.path.join(tmp, "model.json")
        run([args.cvtocc, "inspect-model", "--config", CONFIG, "--no-names", "--json", summary])
        with open(summary) as f:
            info = json.load(f)
        state = {}
        for p in info["parameters"]:
            state["module." + p["name"]] = torch.randn(p["shape"]) * 0.05
        for b in info["buffers"]:
            shape = b["shape"]
            if b["name"].endswith("num_batches_tracked"):
                state["module." + b["name"]] = torch.tensor(7, dtype=torch.int64)
            elif b["name"].endswith("running_var"):
                state["module." + b["name"]] = torch.rand(shape) + 0.5
            else:
                state["module." + b["name"]] = torch.randn(shape) * 0.1
        ckpt = os.path.join(tmp, "epoch_1.pth")
        torch.save({"state_dict": state, "meta": {"epoch": 1}}, ckpt)
        weights = os.path.join(tmp, "weights.safetensors")
        run([sys.executable, os.path.join(ROOT, "tools", "pth_to_safetensors.py"), ckpt, weights,
             "--strip-prefix", "module."])

        inputs = os.path.join(tmp, "inputs.safetensors")
        ego2img = torch.eye(4, dtype=torch.float64).repeat(5, 1, 1)
        ego2img[:, 0, 0] = ego2img[:, 1, 1] = 80.0
        ego2img[:, 0, 2], ego2img[:, 1, 2] = 80.0, 48.0
        pth_to_safetensors.write_safetensors(inputs, [
            ("images", torch.rand(5, 3, 96, 160) * 255),
            ("ego2img", ego2img),
            ("image_size", torch.tensor([96, 160], dtype=torch.int64)),
        ], {})
        outs = []
        for seed in ("1", "2"):
            out = os.path.join(tmp, f"out{seed}.safetensors")
            run([args.cvtocc, "--seed", seed, "run-module", "--config", CONFIG, "--module", "model",
                 "--inputs", inputs, "--weights", weights, "--out", out])
            outs.append(read_safetensors(out))
        assert list(outs[0]["logits"].shape) == [50, 50, 8, 16], outs[0]["logits"].shape
        for k in outs[0]:
            assert torch.equal(outs[0][k], outs[1][k]), f"{k}: the loaded weights do not determine the output"

        # A float16 checkpoint: refused as it is (no silent cast), loaded after --float32.
        half = {k: (v.half() if v.is_floating_point() else v) for k, v in state.items()}
        half_ckpt = os.path.join(tmp, "half.pth")
        torch.save({"state_dict": half}, half_ckpt)
        half_weights = os.path.join(tmp, "half.safetensors")
        run([sys.executable, os.path.join(ROOT, "tools", "pth_to_safetensors.py"), half_ckpt, half_weights,
             "--strip-prefix", "module."])
        p = run([args.cvtocc, "run-module", "--config", CONFIG, "--module", "model", "--inputs", inputs,
                 "--weights", half_weights, "--out", os.path.join(tmp, "half_out.safetensors")], expect_ok=False)
        assert p.returncode == 1, (p.returncode, p.stderr)
        assert "mis-typed" in p.stderr and "(file Half, model Float)" in p.stderr, p.stderr
        run([sys.executable, os.path.join(ROOT, "tools", "pth_to_safetensors.py"), half_ckpt, half_weights,
             "--strip-prefix", "module.", "--float32"])
        run([args.cvtocc, "run-module", "--config", CONFIG, "--module", "model", "--inputs", inputs,
             "--weights", half_weights, "--out", os.path.join(tmp, "half_out.safetensors")])

        # An unknown key and a missing one are both named.
        del state["module.img_neck.fpn_convs.0.conv.bias"]
        state["module.img_backbone.layer9.weight"] = torch.zeros(3)
        torch.save({"state_dict": state}, ckpt)
        run([sys.executable, os.path.join(ROOT, "tools", "pth_to_safetensors.py"), ckpt, weights,
             "--strip-prefix", "module."])
        p = run([args.cvtocc, "run-module", "--config", CONFIG, "--module", "model", "--inputs", inputs,
                 "--weights", weights, "--out", os.path.join(tmp, "bad.safetensors")], expect_ok=False)
        assert p.returncode == 1, (p.returncode, p.stderr)
        assert "1 unknown: img_backbone.layer9.weight" in p.stderr, p.stderr
        assert "1 missing: img_neck.fpn_convs.0.conv.bias" in p.stderr, p.stderr
        assert weights in p.stderr, p.stderr
        assert not os.path.exists(os.path.join(tmp, "bad.safetensors"))
    print("pth_to_safetensors: OK")


if __name__ == "__main__":
    main()
