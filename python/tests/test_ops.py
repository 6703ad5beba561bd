"""cvtocc_ops from Python: each op against a pure-PyTorch reference written here (not the C++ one), its backward
by torch.autograd.gradcheck in double, and its refusals of bad shapes as Python exceptions with the op's message.

    PYTHONPATH=python python3 -m unittest discover -s python/tests -v     (make test runs it once the extension is built)
"""
import unittest

import torch
import torch.nn.functional as F

import cvtocc_ops as ops

torch.manual_seed(0)


# ---- pure-PyTorch references -------------------------------------------------------------------------------------

def ms_deform_attn_ref(value, shapes, starts, loc, weights):
    """Per level, grid_sample of the value map at the locations (mmcv's ms_deform_attn_core_pytorch)."""
    B, S, H, D = value.shape
    _, Q, _, L, P, _ = loc.shape
    sizes = [int(h) * int(w) for h, w in shapes.tolist()]
    per_level = value.split(sizes, dim=1)
    grids = 2 * loc - 1
    sampled = []
    for level, (h, w) in enumerate(shapes.tolist()):
        v = per_level[level].flatten(2).transpose(1, 2).reshape(B * H, D, h, w)
        g = grids[:, :, :, level].transpose(1, 2).flatten(0, 1)  # (B*H, Q, P, 2)
        sampled.append(F.grid_sample(v, g, mode="bilinear", padding_mode="zeros", align_corners=False))
    w = weights.transpose(1, 2).reshape(B * H, 1, Q, L * P)
    out = (torch.stack(sampled, dim=-2).flatten(-2) * w).sum(-1).view(B, H * D, Q)
    return out.transpose(1, 2).contiguous()


def bilinear_zero(img, y, x):
    """img (C, H, W) sampled at pixel coordinates y, x (any shape; pixel centres on integers), zero outside."""
    C, H, W = img.shape
    y0, x0 = torch.floor(y), torch.floor(x)
    out = 0
    for dy in (0, 1):
        for dx in (0, 1):
            yy, xx = y0 + dy, x0 + dx
            wgt = (1 - (y - yy).abs()) * (1 - (x - xx).abs())
            inside = (yy >= 0) & (yy <= H - 1) & (xx >= 0) & (xx <= W - 1)
            yi = yy.clamp(0, H - 1).long()
            xi = xx.clamp(0, W - 1).long()
            out = out + img[:, yi, xi] * (wgt * inside)
    return out


def deform_conv_ref(inp, offset, mask, weight, bias, stride=1, padding=1, dilation=1):
    """DCNv2 tap by tap: tap k = i*kw + j of output (y, x) reads (y*s - p + i*d + dy, x*s - p + j*d + dx)."""
    N, C, H, W = inp.shape
    O, _, kh, kw = weight.shape
    Ho, Wo = offset.shape[2], offset.shape[3]
    ys = torch.arange(Ho, dtype=inp.dtype).view(Ho, 1) * stride - padding
    xs = torch.arange(Wo, dtype=inp.dtype).view(1, Wo) * stride - padding
    outs = []
    for n in range(N):
        acc = torch.zeros(O, Ho, Wo, dtype=inp.dtype)
        for i in range(kh):
            for j in range(kw):
                k = i * kw + j
                y = ys + i * dilation + offset[n, 2 * k]
                x = xs + j * dilation + offset[n, 2 * k + 1]
                col = bilinear_zero(inp[n], y, x) * mask[n, k]  # (C, Ho, Wo)
                acc = acc + torch.einsum("oc,chw->ohw", weight[:, :, i, j], col)
        outs.append(acc if bias is None else acc + bias.view(O, 1, 1))
    return torch.stack(outs)


def grid_centres(pcr, vs):
    """Voxel centres (X, Y, Z, 3) float64 of a range and voxel size."""
    axes = [torch.arange(int(round((pcr[a + 3] - pcr[a]) / vs[a])), dtype=torch.float64) for a in range(3)]
    axes = [pcr[a] + (axes[a] + 0.5) * vs[a] for a in range(3)]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), -1)


def cost_volume_ref(volumes, curr_to_frame, scales, pcr, vs, slots, strict=True, origins=None):
    """The authors' construction: every voxel centre scaled about the ego origin (or about its own origin o:
    o + s (p - o)), warped into each frame, sampled trilinearly (grid_sample, zeros outside), zero where the warped
    point is not strictly inside the range."""
    T, C, Z, Y, X = volumes.shape
    S = len(scales)
    c = grid_centres(pcr, vs)  # (X, Y, Z, 3)
    o = torch.zeros_like(c) if origins is None else origins.permute(2, 1, 0, 3)  # (Z, Y, X, 3) -> (X, Y, Z, 3)
    lo = torch.tensor(pcr[:3], dtype=torch.float64)
    hi = torch.tensor(pcr[3:], dtype=torch.float64)
    frames = []
    for t in range(T):
        per_scale = []
        for s in scales:
            p = torch.cat([o + s * (c - o), torch.ones_like(c[..., :1])], -1) @ curr_to_frame[t].t()
            q = p[..., :3]
            g = (2 * (q - lo) / (hi - lo) - 1).to(volumes.dtype).permute(2, 1, 0, 3)  # (Z, Y, X, 3) as (x, y, z)
            v = F.grid_sample(volumes[t:t + 1], g.unsqueeze(0), mode="bilinear", padding_mode="zeros",
                              align_corners=False)[0]  # (C, Z, Y, X)
            if strict:
                inside = ((q > lo) & (q < hi)).all(-1).permute(2, 1, 0)
                v = v * inside.to(v.dtype)
            per_scale.append(v)
        frames.append(torch.stack(per_scale))
    out = torch.stack(frames)  # (T, S, C, Z, Y, X)
    if slots > T:
        out = torch.cat([out.new_zeros((slots - T,) + out.shape[1:]), out])
    return out.reshape(slots * S * C, Z, Y, X)


def voxel_pooling_ref(depth, features, index, num_voxels):
    N, D, H, W = depth.shape
    C = features.shape[-1]
    points = (depth.unsqueeze(-1) * features.unsqueeze(1)).reshape(-1, C)  # (N*D*H*W, C)
    idx = index.reshape(-1)
    keep = idx >= 0
    return torch.zeros(num_voxels, C, dtype=depth.dtype).index_add(0, idx[keep], points[keep])


def stereo_ref(cur, prev, grid, valid, groups):
    N, C, H, W = cur.shape
    M, _, K = grid.shape[0], grid.shape[1], grid.shape[2]
    total = torch.zeros(N, groups, K, H, W, dtype=cur.dtype)
    for m in range(M):
        g = grid[m].reshape(1, N * K * H, W, 2)
        s = F.grid_sample(prev[m:m + 1], g, mode="bilinear", padding_mode="zeros", align_corners=False)
        s = s.reshape(C, N, K, H, W).permute(1, 0, 2, 3, 4)  # (N, C, K, H, W)
        corr = (cur.unsqueeze(2) * s).reshape(N, groups, C // groups, K, H, W).sum(2)
        total = total + corr * valid[m].unsqueeze(1).to(cur.dtype)
    count = valid.sum(0).clamp(min=1).unsqueeze(1).to(cur.dtype)  # (N, 1, K, H, W)
    return total / count


# ---- small inputs ------------------------------------------------------------------------------------------------

def deform_attn_inputs(dtype):
    shapes = torch.tensor([[4, 5], [2, 3]], dtype=torch.int64)
    starts = torch.tensor([0, 20], dtype=torch.int64)
    value = torch.randn(1, 26, 2, 3, dtype=dtype)
    loc = torch.rand(1, 4, 2, 2, 2, 2, dtype=dtype) * 1.2 - 0.1  # some just outside the maps
    weights = torch.rand(1, 4, 2, 2, 2, dtype=dtype)
    return value, shapes, starts, loc, weights


def deform_conv_inputs(dtype):
    inp = torch.randn(1, 3, 5, 6, dtype=dtype)
    offset = torch.randn(1, 18, 5, 6, dtype=dtype) * 1.5
    mask = torch.rand(1, 9, 5, 6, dtype=dtype)
    weight = torch.randn(4, 3, 3, 3, dtype=dtype)
    bias = torch.randn(4, dtype=dtype)
    return inp, offset, mask, weight, bias


PCR = [-4.0, -4.0, -1.0, 4.0, 4.0, 1.0]
VS = [1.0, 1.0, 0.5]  # an 8 x 8 x 4 grid


def poses(T, dtype=torch.float64):
    """curr_to_frame of T frames driving +x, with a little yaw: inv(P_k) P_t, identity for the current."""
    out = []
    for k in range(T):
        a = 0.05 * (T - 1 - k)
        m = torch.eye(4, dtype=dtype)
        m[0, 0], m[0, 1], m[1, 0], m[1, 1] = torch.cos(torch.tensor(a)), -torch.sin(torch.tensor(a)), \
            torch.sin(torch.tensor(a)), torch.cos(torch.tensor(a))
        m[0, 3] = 0.7 * (T - 1 - k)
        out.append(m)
    return torch.stack(out)


class Ops(unittest.TestCase):
    def assertClose(self, a, b, tol):
        self.assertEqual(a.shape, b.shape)
        err = (a - b).abs().max().item() if a.numel() else 0.0
        self.assertLessEqual(err, tol, f"max |a - b| = {err}")

    # ---- ms_deform_attn ----
    def test_ms_deform_attn_matches_the_reference(self):
        args = deform_attn_inputs(torch.float32)
        self.assertClose(ops.ms_deform_attn(*args), ms_deform_attn_ref(*args), 1e-5)
        self.assertClose(ops.ms_deform_attn_reference(*args), ms_deform_attn_ref(*args), 1e-5)

    def test_ms_deform_attn_gradcheck(self):
        value, shapes, starts, loc, weights = deform_attn_inputs(torch.float64)
        for t in (value, loc, weights):
            t.requires_grad_(True)
        self.assertTrue(torch.autograd.gradcheck(
            lambda v, l, w: ops.ms_deform_attn(v, shapes, starts, l, w), (value, loc, weights)))

    def test_ms_deform_attn_refuses_bad_shapes(self):
        value, shapes, starts, loc, weights = deform_attn_inputs(torch.float32)
        with self.assertRaisesRegex(RuntimeError, "ms_deform_attn"):
            ops.ms_deform_attn(value[:, :20], shapes, starts, loc, weights)

    # ---- modulated_deform_conv2d ----
    def test_modulated_deform_conv2d_matches_the_reference(self):
        args = deform_conv_inputs(torch.float32)
        self.assertClose(ops.modulated_deform_conv2d(*args), deform_conv_ref(*args), 1e-4)
        no_bias = args[:4]
        self.assertClose(ops.modulated_deform_conv2d(*no_bias), deform_conv_ref(*no_bias, None), 1e-4)

    def test_modulated_deform_conv2d_stride_and_dilation(self):
        inp = torch.randn(1, 2, 9, 8)
        offset = torch.randn(1, 18, 5, 4)  # stride 2, padding 2, dilation 2: 5 x 4 outputs
        mask = torch.rand(1, 9, 5, 4)
        weight = torch.randn(3, 2, 3, 3)
        out = ops.modulated_deform_conv2d(inp, offset, mask, weight, None, stride=2, padding=2, dilation=2)
        self.assertClose(out, deform_conv_ref(inp, offset, mask, weight, None, 2, 2, 2), 1e-4)

    def test_modulated_deform_conv2d_gradcheck(self):
        inp, offset, mask, weight, bias = deform_conv_inputs(torch.float64)
        for t in (inp, offset, mask, weight, bias):
            t.requires_grad_(True)
        self.assertTrue(torch.autograd.gradcheck(ops.modulated_deform_conv2d, (inp, offset, mask, weight, bias)))

    def test_modulated_deform_conv2d_refuses_bad_shapes(self):
        inp, offset, mask, weight, bias = deform_conv_inputs(torch.float32)
        with self.assertRaisesRegex(RuntimeError, "modulated_deform_conv2d"):
            ops.modulated_deform_conv2d(inp, offset[:, :17], mask, weight, bias)

    # ---- cost_volume_sample and cost_volume_conv ----
    def test_cost_volume_sample_matches_the_authors_construction(self):
        T, scales = 3, [0.8, 1.0, 1.15]
        volumes = torch.randn(T, 2, 4, 8, 8)
        c2f = poses(T)
        ref = cost_volume_ref(volumes, c2f, scales, PCR, VS, slots=4)
        self.assertClose(ops.cost_volume_sample(volumes, c2f, scales, PCR, VS, 4), ref, 1e-5)
        self.assertEqual(ops.cost_volume_sample(volumes, c2f, scales, PCR, VS, 4)[:6].abs().max().item(), 0.0)
        self.assertClose(ops.cost_volume_sample(volumes, c2f, scales, PCR, VS, 3, mask="padding_only"),
                         cost_volume_ref(volumes, c2f, scales, PCR, VS, 3, strict=False), 1e-5)

    def test_cost_volume_sample_about_per_voxel_origins(self):
        volumes = torch.randn(2, 2, 4, 8, 8)
        c2f = poses(2)
        origins = torch.randn(4, 8, 8, 3, dtype=torch.float64) * 2  # (Z, Y, X, 3)
        out = ops.cost_volume_sample(volumes, c2f, [0.8, 1.2], PCR, VS, 2, origins=origins)
        self.assertClose(out, cost_volume_ref(volumes, c2f, [0.8, 1.2], PCR, VS, 2, origins=origins), 1e-5)
        self.assertGreater((out - ops.cost_volume_sample(volumes, c2f, [0.8, 1.2], PCR, VS, 2)).abs().max().item(), 0.1)

    def test_cost_volume_sample_gradcheck(self):
        volumes = torch.randn(2, 2, 4, 8, 8, dtype=torch.float64, requires_grad=True)
        c2f = poses(2)
        self.assertTrue(torch.autograd.gradcheck(
            lambda v: ops.cost_volume_sample(v, c2f, [0.9, 1.1], PCR, VS, 2), (volumes,)))

    def test_cost_volume_conv_is_the_conv_of_the_volume(self):
        T, scales = 2, [0.9, 1.0, 1.1]
        frames = [torch.randn(2, 4, 8, 8) for _ in range(T)]
        weight = torch.randn(3, 3 * 3 * 2, 3, 3, 3) * 0.1
        bias = torch.randn(3)
        c2f = poses(T)
        volume = cost_volume_ref(torch.stack(frames), c2f, scales, PCR, VS, 3)
        ref = F.conv3d(volume.unsqueeze(0), weight, bias, padding=1)
        # Small blocks: the fused op convolves the volume a scale at a time.
        out = ops.cost_volume_conv(frames, c2f, scales, PCR, VS, 3, weight, bias, block_bytes=4 * 2 * 4 * 8 * 8)
        self.assertClose(out, ref, 1e-4)

    def test_cost_volume_conv_gradcheck(self):
        frames = [torch.randn(1, 4, 8, 8, dtype=torch.float64, requires_grad=True) for _ in range(2)]
        weight = (torch.randn(2, 2 * 2 * 1, 3, 3, 3, dtype=torch.float64) * 0.1).requires_grad_(True)
        bias = torch.randn(2, dtype=torch.float64, requires_grad=True)
        c2f = poses(2)
        self.assertTrue(torch.autograd.gradcheck(
            lambda a, b, w, bb: ops.cost_volume_conv([a, b], c2f, [0.9, 1.1], PCR, VS, 2, w, bb, block_bytes=2048),
            (frames[0], frames[1], weight, bias)))

    def test_cost_volume_refuses_bad_input(self):
        volumes = torch.randn(2, 2, 4, 8, 8)
        with self.assertRaisesRegex(RuntimeError, "cost_volume"):
            ops.cost_volume_sample(volumes, poses(3), [1.0], PCR, VS, 3)  # 3 poses for 2 frames
        with self.assertRaisesRegex(RuntimeError, "point_cloud_range takes 6"):
            ops.cost_volume_sample(volumes, poses(2), [1.0], PCR[:5], VS, 2)
        with self.assertRaisesRegex(RuntimeError, "mask 'nearest'"):
            ops.cost_volume_sample(volumes, poses(2), [1.0], PCR, VS, 2, mask="nearest")
        with self.assertRaisesRegex(RuntimeError, "block_bytes"):
            ops.cost_volume_conv(list(volumes), poses(2), [1.0], PCR, VS, 2, torch.randn(1, 4, 3, 3, 3), block_bytes=-1)

    # ---- voxel_pooling ----
    def voxel_inputs(self, dtype):
        depth = torch.softmax(torch.randn(2, 3, 4, 5, dtype=dtype), 1)
        features = torch.randn(2, 4, 5, 6, dtype=dtype)
        index = torch.randint(-1, 10, (2, 3, 4, 5))
        return depth, features, index

    def test_voxel_pooling_matches_the_reference(self):
        depth, features, index = self.voxel_inputs(torch.float32)
        self.assertClose(ops.voxel_pooling(depth, features, index, 10), voxel_pooling_ref(depth, features, index, 10),
                         1e-5)

    def test_voxel_pooling_gradcheck(self):
        depth, features, index = self.voxel_inputs(torch.float64)
        depth.requires_grad_(True)
        features.requires_grad_(True)
        self.assertTrue(torch.autograd.gradcheck(lambda d, f: ops.voxel_pooling(d, f, index, 10), (depth, features)))

    def test_voxel_pooling_refuses_bad_input(self):
        depth, features, index = self.voxel_inputs(torch.float32)
        with self.assertRaisesRegex(RuntimeError, "voxel_pooling"):
            ops.voxel_pooling(depth, features, index, 5)  # indices up to 9 for 5 voxels

    # ---- stereo_correlation ----
    def stereo_inputs(self, dtype):
        cur = torch.randn(2, 4, 3, 5, dtype=dtype)
        prev = torch.randn(2, 4, 6, 7, dtype=dtype)
        grid = torch.rand(2, 2, 3, 3, 5, 2, dtype=dtype) * 2.2 - 1.1
        valid = torch.rand(2, 2, 3, 3, 5) > 0.3
        return cur, prev, grid, valid

    def test_stereo_correlation_matches_the_reference(self):
        cur, prev, grid, valid = self.stereo_inputs(torch.float32)
        self.assertClose(ops.stereo_correlation(cur, prev, grid, valid, 2), stereo_ref(cur, prev, grid, valid, 2), 1e-5)

    def test_stereo_correlation_gradcheck(self):
        cur, prev, grid, valid = self.stereo_inputs(torch.float64)
        cur.requires_grad_(True)
        self.assertTrue(torch.autograd.gradcheck(lambda c: ops.stereo_correlation(c, prev, grid, valid, 2), (cur,)))

    def test_stereo_correlation_refuses_bad_input(self):
        cur, prev, grid, valid = self.stereo_inputs(torch.float32)
        with self.assertRaisesRegex(RuntimeError, "stereo_correlation"):
            ops.stereo_correlation(cur, prev, grid, valid, 3)  # 4 channels in 3 groups
        with self.assertRaisesRegex(RuntimeError, "stereo_correlation: differentiable in cur only"):
            ops.stereo_correlation(cur, prev.requires_grad_(True), grid, valid, 2)  # the history is detached

    # ---- conv3d_depth_slices ----
    def test_conv3d_depth_slices_matches_conv3d(self):
        x = torch.randn(2, 3, 5, 6, 7)
        w = torch.randn(4, 3, 3, 3, 3)
        b = torch.randn(4)
        for fused in (True, False):
            self.assertClose(ops.conv3d_depth_slices(x, w, b, [1, 1, 1], fused), F.conv3d(x, w, b, padding=1), 1e-4)
        self.assertClose(ops.conv3d_depth_slices_reference(x, w, b, [1, 1, 1]), F.conv3d(x, w, b, padding=1), 1e-5)
        # A kernel deeper than it is wide, with uneven padding.
        w = torch.randn(4, 3, 5, 3, 1)
        self.assertClose(ops.conv3d_depth_slices(x, w, None, [2, 1, 0]), F.conv3d(x, w, None, padding=(2, 1, 0)), 1e-4)

    def test_conv3d_depth_slices_gradcheck(self):
        x = torch.randn(1, 2, 4, 3, 3, dtype=torch.float64, requires_grad=True)
        w = torch.randn(2, 2, 3, 3, 3, dtype=torch.float64, requires_grad=True)
        b = torch.randn(2, dtype=torch.float64, requires_grad=True)
        for fused in (True, False):
            self.assertTrue(torch.autograd.gradcheck(
                lambda x_, w_, b_: ops.conv3d_depth_slices(x_, w_, b_, [1, 1, 1], fused), (x, w, b)))

    def test_conv3d_depth_slices_refuses_bad_input(self):
        with self.assertRaisesRegex(RuntimeError, "padding takes 3"):
            ops.conv3d_depth_slices(torch.randn(1, 2, 4, 3, 3), torch.randn(2, 2, 3, 3, 3), None, [1, 1])
        with self.assertRaises(RuntimeError):
            ops.conv3d_depth_slices(torch.randn(1, 2, 4, 3, 3), torch.randn(2, 3, 3, 3, 3), None, [1, 1, 1])


if __name__ == "__main__":
    unittest.main()
