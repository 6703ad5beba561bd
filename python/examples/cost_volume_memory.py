"""The cost volume at paper scale two ways: the authors' construction (its grid_sample form, written here as their
code builds it) and cvtocc_ops, on the same input; time and peak memory of each.

    PYTHONPATH=python python3 python/examples/cost_volume_memory.py [--small] [--device cpu|cuda]

The input is CVT-Occ's on Occ3D-Waymo: 7 frames (the current one last) of 16-channel feature volumes on the
200 x 200 x 16 grid of 0.4 m voxels, 9 line-of-sight scales (0.8 ... 1.2), and TemporalNet's first 3x3x3
convolution (1008 -> 16 channels), which reads the 7 * 9 * 16 = 1008-channel cost volume. Four runs:

  authors' volume      every voxel centre scaled, warped into each frame and sampled by grid_sample, per frame and
                       scale, masked, stacked: the (1008, 16, 200, 200) volume (2.6 GB in float32)
  cvtocc_ops volume    cost_volume_sample: the same volume, written straight into its layout
  authors' head        the authors' volume, then conv3d
  cvtocc_ops head      cost_volume_conv: the sampling fused with the convolution, block by block, so the volume
                       never exists whole

Each run is a child process of its own; on the CPU its peak is the child's peak resident memory (ru_maxrss) above
that of a child that only builds the inputs, on CUDA torch.cuda.max_memory_allocated above the inputs. --small runs a 50 x 50 x 8 grid.
"""
import argparse
import math
import os
import resource
import subprocess
import sys
import time

import torch
import torch.nn.functional as F


def problem(small):
    if small:
        pcr, vs = [-40.0, -40.0, -1.0, 40.0, 40.0, 5.4], [1.6, 1.6, 0.8]
    else:
        pcr, vs = [-40.0, -40.0, -1.0, 40.0, 40.0, 5.4], [0.4, 0.4, 0.4]
    dims = [int(round((pcr[a + 3] - pcr[a]) / vs[a])) for a in range(3)]  # X, Y, Z
    return pcr, vs, dims, [0.8 + 0.05 * i for i in range(9)], 7, 16


def inputs(small, device):
    pcr, vs, (X, Y, Z), scales, T, C = problem(small)
    g = torch.Generator().manual_seed(0)
    volumes = torch.randn(T, C, Z, Y, X, generator=g).to(device)
    c2f = []
    for k in range(T):  # frames 0.5 s apart, driving +x at 10 m/s with a slight turn
        a = 0.02 * (T - 1 - k)
        m = torch.eye(4, dtype=torch.float64)
        m[0, 0], m[0, 1], m[1, 0], m[1, 1] = math.cos(a), -math.sin(a), math.sin(a), math.cos(a)
        m[0, 3] = 5.0 * (T - 1 - k)
        c2f.append(m)
    weight = (torch.randn(16, T * len(scales) * C, 3, 3, 3, generator=g) * 0.01).to(device)
    return volumes, torch.stack(c2f), scales, pcr, vs, weight


def authors_volume(volumes, curr_to_frame, scales, pcr, vs):
    """The authors' construction, as their code builds it (all frames and scales at once): the reference grid of voxel
    centres in float64, repeated per scale and per frame, made homogeneous, warped by a broadcast matmul (which
    materialises each frame's 4 x 4 matrix per point), cut to xyz, normalised to [-1, 1] in float32; the features
    repeated per scale; one grid_sample (trilinear, zeros) over all frames x scales; the strict range mask; the
    permute and reshape into TemporalNet's (frame, scale, channel) order."""
    T, C, Z, Y, X = volumes.shape
    S = len(scales)
    dev = volumes.device
    axes = [pcr[a] + (torch.arange(n, dtype=torch.float64, device=dev) + 0.5) * vs[a] for a, n in enumerate((X, Y, Z))]
    ref = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1)  # (w, h, z, 3)
    sc = torch.tensor(scales, dtype=torch.float64, device=dev).view(S, 1, 1, 1, 1)
    points = (ref.unsqueeze(0) * sc).unsqueeze(-2).repeat(1, 1, 1, 1, T, 1)  # (S, w, h, z, T, 3)
    homo = torch.cat([points, torch.ones_like(points[..., :1])], -1).unsqueeze(-1)  # (S, w, h, z, T, 4, 1)
    warped = torch.matmul(curr_to_frame.to(dev).view(1, 1, 1, 1, T, 4, 4), homo)[..., :3, 0]  # (S, w, h, z, T, 3)
    lo = torch.tensor(pcr[:3], dtype=torch.float64, device=dev)
    hi = torch.tensor(pcr[3:], dtype=torch.float64, device=dev)
    inside = ((warped > lo) & (warped < hi)).all(-1)  # (S, w, h, z, T)
    grid = ((warped - lo) / (hi - lo) * 2 - 1).float()
    grid = grid.permute(4, 0, 3, 2, 1, 5).reshape(T * S, Z, Y, X, 3)  # (T*S, z, h, w, xyz)
    feats = volumes.unsqueeze(1).repeat(1, S, 1, 1, 1, 1).reshape(T * S, C, Z, Y, X)  # features repeated per scale
    sampled = F.grid_sample(feats, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    sampled = sampled * inside.permute(4, 0, 3, 2, 1).reshape(T * S, 1, Z, Y, X).to(sampled.dtype)
    return sampled.reshape(T * S * C, Z, Y, X)  # channel (t * S + s) * C + c


def run(variant, small, device):
    import cvtocc_ops

    torch.set_num_threads(os.cpu_count() or 1)  # Debian's LibTorch starts with one intra-op thread
    volumes, c2f, scales, pcr, vs, weight = inputs(small, device)
    T = volumes.shape[0]
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
    start = time.perf_counter()
    with torch.no_grad():
        if variant == "inputs":
            out = volumes
        elif variant == "authors_volume":
            out = authors_volume(volumes, c2f, scales, pcr, vs)
        elif variant == "ops_volume":
            out = cvtocc_ops.cost_volume_sample(volumes, c2f, scales, pcr, vs, T)
        elif variant == "authors_head":
            out = F.conv3d(authors_volume(volumes, c2f, scales, pcr, vs).unsqueeze(0), weight, padding=1)
        elif variant == "ops_head":
            out = cvtocc_ops.cost_volume_conv(list(volumes), c2f, scales, pcr, vs, T, weight)
        else:
            raise SystemExit(f"unknown variant {variant}")
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    if device.startswith("cuda"):
        peak = torch.cuda.max_memory_allocated() - base
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # this process's peak resident memory
    # After the peak, so that the check's own memory is not counted; weighted by position, so that a wrong layout
    # (channel order, axes) does not give the same sum. In slices, so as not to double a large output.
    flat = out.reshape(-1)
    checksum, step = 0.0, 1 << 24
    for i in range(0, flat.numel(), step):
        part = flat[i:i + step].double()
        checksum += float((part.abs() * torch.arange(i, i + part.numel(), dtype=torch.float64, device=part.device)
                           .mul_(1.0 / flat.numel()).add_(1.0)).sum())
    print(f"{seconds} {peak} {checksum}")


def child(variant, small, device):
    args = [sys.executable, __file__, "--child", variant, "--device", device] + (["--small"] if small else [])
    done = subprocess.run(args, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"cost_volume_memory: the {variant} run failed:\n{done.stderr.strip()}")
    seconds, peak, checksum = done.stdout.split()[-3:]
    return float(seconds), int(peak), float(checksum)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--small", action="store_true", help="a 50 x 50 x 8 grid instead of 200 x 200 x 16")
    ap.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        run(a.child, a.small, a.device)
        return
    _, _, (X, Y, Z), scales, T, C = problem(a.small)
    print(f"cost volume of {T} frames x {len(scales)} scales x {C} channels on a {X} x {Y} x {Z} grid "
          f"({T * len(scales) * C * X * Y * Z * 4 / 2**30:.2f} GiB in float32), on {a.device}, "
          f"torch {torch.__version__}, {os.cpu_count()} threads")
    base = child("inputs", a.small, a.device)
    results = {}
    for variant in ("ops_head", "ops_volume", "authors_volume", "authors_head"):
        results[variant] = child(variant, a.small, a.device)
    names = {"authors_volume": "authors' volume", "ops_volume": "cvtocc_ops volume",
             "authors_head": "authors' volume + conv3d", "ops_head": "cvtocc_ops cost_volume_conv"}
    print(f"{'construction':<30} {'seconds':>9} {'peak above inputs':>18}")
    for variant in ("authors_volume", "ops_volume", "authors_head", "ops_head"):
        seconds, peak, _ = results[variant]
        mem = f"{(peak if a.device.startswith('cuda') else peak - base[1]) / 2**30:.2f} GiB"
        print(f"{names[variant]:<30} {seconds:9.2f} {mem:>18}")
    same = abs(results["ops_volume"][2] - results["authors_volume"][2]) <= 1e-4 * abs(results["authors_volume"][2])
    close = abs(results["ops_head"][2] - results["authors_head"][2]) <= 1e-3 * abs(results["authors_head"][2])
    print(f"outputs agree (checksums): volume {'yes' if same else 'NO'}, head {'yes' if close else 'NO'}")
    if not (same and close):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
