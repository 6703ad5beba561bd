#!/usr/bin/env python3
"""Regenerates tests/data/golden/: small .npy/.npz files written by numpy itself, which the C++ reader must
read exactly (tests/data/npy_test.cpp holds the expected values).

    python3 tools/make_npy_golden.py tests/data/golden
"""
import os
import sys

import numpy as np


def main(out):
    os.makedirs(out, exist_ok=True)
    a = np.arange(24, dtype=np.float32).reshape(2, 3, 4) * 0.5 - 3.0
    np.save(os.path.join(out, "c_order_f32.npy"), a)
    np.save(os.path.join(out, "fortran_i64.npy"), np.asfortranarray(np.arange(6, dtype=np.int64).reshape(2, 3) * 7 - 5))
    np.save(os.path.join(out, "big_endian_f64.npy"), np.array([1.5, -2.25, 1e10], dtype=">f8"))
    np.save(os.path.join(out, "bool.npy"), np.array([[True, False], [False, True]]))
    labels = (np.arange(5 * 4 * 3).reshape(5, 4, 3) % 24).astype(np.uint8)
    mask = (np.arange(5 * 4 * 3).reshape(5, 4, 3) % 3 == 0)
    np.savez(os.path.join(out, "savez.npz"), voxel_label=labels, infov=mask, i32=np.array([-1, 2, 3], np.int32))
    np.savez_compressed(os.path.join(out, "savez_compressed.npz"), voxel_label=labels, infov=mask,
                        f64=np.array([[0.1, 0.2]], np.float64))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/data/golden")
