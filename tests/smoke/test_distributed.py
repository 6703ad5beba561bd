#!/usr/bin/env python3
"""Data-parallel training through the cvtocc binary (ctest label `smoke`): c10d Gloo on loopback.

On a small synthetic dataset, tiny CVT-Occ:
- `train --nproc 2` (2 ranks x 1 sample per step) gives the losses of one process with
  `train.samples_per_step=2` (gradient accumulation over the same samples), to float tolerance;
- the same binary started the way torchrun starts it (RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT set by this
  script, no --nproc) gives the same losses as --nproc 2;
- a rank killed mid-run (SIGKILL after a step) ends the job within a bounded time with one line naming the rank;
  `--resume` with two ranks then continues the uninterrupted run's curve;
- only rank 0 writes the work folder;
- `eval --nproc 2` (scenes sharded over the ranks) writes the report and prediction files of one process.
Standard library only.
"""
import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import unittest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG = os.path.join(ROOT, "configs", "tiny", "cvtocc.yaml")
SOLO = os.path.join(ROOT, "configs", "tiny", "solofusion.yaml")
BIN = None
STEPS = 8
# 2 samples a step, epochs of 8 positions (4 steps), a checkpoint every 2 steps.
TRAIN_SET = ["--set", f"train.max_iters={STEPS}", "--set", "train.checkpoint_interval=2",
             "--set", "train.schedule.warmup_iters=2", "--set", "train.epoch_length=8"]


def run(*args, ok=True, env=None, timeout=600):
    p = subprocess.run([BIN, "--log-level", "warn", *args], capture_output=True, text=True, env=env, timeout=timeout)
    if ok and p.returncode != 0:
        raise AssertionError(f"cvtocc {' '.join(args)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return p


def log_of(work):
    with open(os.path.join(work, "train.jsonl")) as f:
        return [json.loads(l) for l in f]


def losses(work):
    return {j["step"]: j["loss"] for j in log_of(work)}


class DataParallel(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="cvtocc_dist_")
        cls.data = os.path.join(cls.tmp, "data")
        # Two val scenes, so that a two-rank evaluation gives each rank one.
        run("synth", "--preset", "tiny", "--out", cls.data, "--scenes", "4", "--val-scenes", "2", "--frames", "8")
        cls.two = os.path.join(cls.tmp, "two_ranks")
        run("--threads", "1", "train", "--config", CONFIG, "--data", cls.data, "--work-dir", cls.two, *TRAIN_SET,
            "--nproc", "2")

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def assert_same_curve(self, a, b, tol=1e-5):
        self.assertEqual(sorted(a), sorted(b))
        for s in a:
            self.assertLessEqual(abs(a[s] - b[s]), tol * max(1.0, abs(b[s])), f"step {s}: {a[s]} vs {b[s]}")

    def test_1_two_ranks_equal_one_process_accumulating_two_samples(self):
        one = os.path.join(self.tmp, "one_rank")
        run("--threads", "1", "train", "--config", CONFIG, "--data", self.data, "--work-dir", one, *TRAIN_SET,
            "--set", "train.samples_per_step=2")
        self.assertEqual(sorted(losses(self.two)), list(range(1, STEPS + 1)))
        self.assert_same_curve(losses(self.two), losses(one))
        for line in log_of(self.two):
            self.assertEqual((line["ranks"], line["samples"]), (2, 2))
            self.assertIn("communication", line["split_seconds"])
        for name in ["model.safetensors", "checkpoints/latest.safetensors", "config.yaml"]:
            self.assertTrue(os.path.exists(os.path.join(self.two, name)), name)
        # Rank 0 alone writes: no second log, no stray files.
        self.assertEqual(sorted(os.listdir(self.two)), sorted(os.listdir(one)))

    def test_2_the_torchrun_environment_gives_the_same_run(self):
        work = os.path.join(self.tmp, "torchrun_style")
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        procs = []
        for rank in range(2):
            env = dict(os.environ, RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                       MASTER_PORT=str(port))
            procs.append(subprocess.Popen([BIN, "--log-level", "warn", "--threads", "1", "train", "--config", CONFIG,
                                           "--data", self.data, "--work-dir", work, *TRAIN_SET], env=env,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        for p in procs:
            _, err = p.communicate(timeout=600)
            self.assertEqual(p.returncode, 0, err[-2000:])
        self.assert_same_curve(losses(work), losses(self.two), tol=0)

    def test_3_a_killed_rank_ends_the_job_and_resume_continues_the_curve(self):
        work = os.path.join(self.tmp, "killed")
        t0 = time.monotonic()
        p = run("--threads", "1", "train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET,
                "--nproc", "2", "--abort-after-step", "5", "--abort-rank", "1", ok=False)
        elapsed = time.monotonic() - t0
        self.assertEqual(p.returncode, 1, p.stderr)
        lines = [l for l in p.stderr.strip().splitlines() if l.startswith("cvtocc: error:")]
        # The surviving rank's own line (its next collective failed), then the launcher's naming the dead rank.
        self.assertEqual(len(lines), 2, p.stderr)
        self.assertIn("rank 0 of 2: ", lines[0])
        self.assertIn("failed: another rank died or timed out (the group of 127.0.0.1:", lines[0])
        self.assertNotIn("c10d", lines[0])
        self.assertIn("train --nproc 2: rank 1 (pid ", lines[-1])
        self.assertIn("killed by signal 9", lines[-1])
        self.assertLess(elapsed, 300)
        self.assertEqual(max(losses(work)), 5)  # rank 0 logged step 5 before rank 1 died; last checkpoint: step 4
        run("--threads", "1", "train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET,
            "--nproc", "2", "--resume")
        self.assert_same_curve(losses(work), losses(self.two), tol=0)

    def test_7_solofusion_streams_across_two_ranks_as_in_one_process_and_resume(self):
        # Two streams of scenes, one a rank: every rank holds both streams' histories (each step shares the
        # frames the other rank computed), so the curve is one process's taking both streams a step, and a run
        # killed after step 5 (last checkpoint: step 4) resumes to the uninterrupted curve exactly.
        K = ["--set", "data.temporal.streams=2"]
        one = os.path.join(self.tmp, "solo_one")
        run("--threads", "1", "train", "--config", SOLO, "--data", self.data, "--work-dir", one, *TRAIN_SET, *K,
            "--set", "train.samples_per_step=2")
        two = os.path.join(self.tmp, "solo_two")
        run("--threads", "1", "train", "--config", SOLO, "--data", self.data, "--work-dir", two, *TRAIN_SET, *K,
            "--nproc", "2")
        self.assertEqual(sorted(losses(two)), list(range(1, STEPS + 1)))
        self.assert_same_curve(losses(two), losses(one))
        self.assertEqual([l["history_frames"] for l in log_of(two)][:2], [0, 6])
        killed = os.path.join(self.tmp, "solo_killed")
        run("--threads", "1", "train", "--config", SOLO, "--data", self.data, "--work-dir", killed, *TRAIN_SET, *K,
            "--nproc", "2", "--abort-after-step", "5", ok=False)
        run("--threads", "1", "train", "--config", SOLO, "--data", self.data, "--work-dir", killed, *TRAIN_SET, *K,
            "--nproc", "2", "--resume")
        self.assert_same_curve(losses(killed), losses(two), tol=0)
        # Four streams, two a step: rank 0 takes streams 0 and 2 in turn (positions 0, 2, 4, ...), rank 1 streams 1
        # and 3, and every rank holds all four; still one process's curve.
        K4 = ["--set", "data.temporal.streams=4"]
        one4, two4 = os.path.join(self.tmp, "solo_one4"), os.path.join(self.tmp, "solo_two4")
        run("--threads", "1", "train", "--config", SOLO, "--data", self.data, "--work-dir", one4, *TRAIN_SET, *K4,
            "--set", "train.samples_per_step=2")
        run("--threads", "1", "train", "--config", SOLO, "--data", self.data, "--work-dir", two4, *TRAIN_SET, *K4,
            "--nproc", "2")
        self.assert_same_curve(losses(two4), losses(one4))
        self.assertEqual([l["stream"] for l in log_of(two4)][:4], [0, 2, 0, 2])  # rank 0's positions 0, 2, 4, 6
        # A step of two frames cannot take distinct streams of one stream: refused in one line.
        p = run("--threads", "1", "train", "--config", SOLO, "--data", self.data, "--work-dir",
                os.path.join(self.tmp, "solo_bad"), *TRAIN_SET, "--nproc", "2", ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertIn("must divide data.temporal.streams (1)", p.stderr)

    def test_4_nproc_under_a_launcher_and_a_batch_larger_than_an_epoch_are_refused(self):
        env = dict(os.environ, RANK="0", WORLD_SIZE="2")
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", os.path.join(self.tmp, "never"),
                "--nproc", "2", env=env, ok=False)
        self.assertEqual(p.returncode, 2, p.stderr)
        self.assertIn("WORLD_SIZE is already set", p.stderr)
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", os.path.join(self.tmp, "never"),
                *TRAIN_SET, "--set", "train.samples_per_step=9", ok=False)
        self.assertEqual(p.returncode, 2, p.stderr)
        self.assertIn("is more than the 8 positions of an epoch", p.stderr)
        self.assertFalse(os.path.exists(os.path.join(self.tmp, "never")))
        # A checkpoint of 2-sample steps resumed with 1-sample steps: refused, naming the checkpoint.
        work = os.path.join(self.tmp, "rebatched")
        shutil.copytree(self.two, work)
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET, "--resume", ok=False)
        self.assertEqual(p.returncode, 1, p.stderr)
        self.assertIn("latest.safetensors: written with steps of 2 samples, and this run's are 1", p.stderr)

    def test_6_nproc_from_a_bare_command_name_found_through_path(self):
        work = os.path.join(self.tmp, "from_path")
        env = dict(os.environ, PATH=os.path.dirname(BIN) + os.pathsep + os.environ.get("PATH", ""))
        p = subprocess.run(["cvtocc", "--log-level", "warn", "--threads", "1", "train", "--config", CONFIG, "--data",
                            self.data, "--work-dir", work, *TRAIN_SET, "--set", "train.max_iters=1", "--nproc", "2"],
                           capture_output=True, text=True, env=env, timeout=600)
        self.assertEqual(p.returncode, 0, p.stderr)
        self.assertEqual(sorted(losses(work)), [1])


    def test_5_eval_with_two_ranks_writes_the_report_of_one_process(self):
        ckpt = os.path.join(self.two, "model.safetensors")
        reports = {}
        for name, flags in (("eval_one", []), ("eval_two", ["--nproc", "2"])):
            out = os.path.join(self.tmp, name)
            run("--threads", "1", "eval", "--config", CONFIG, "--data", self.data, "--ckpt", ckpt, "--out", out,
                "--save-predictions", *flags)
            with open(os.path.join(out, "report.json")) as f:
                reports[name] = json.load(f)
            reports[name + "_files"] = sorted(os.path.relpath(os.path.join(dp, f), out)
                                              for dp, _, fs in os.walk(os.path.join(out, "predictions")) for f in fs)
        one, two = reports["eval_one"], reports["eval_two"]
        self.assertEqual(two["ranks"], 2)
        for key in ["frames", "miou", "miou_nonfree", "per_class_iou", "confusion_matrix", "splits", "ray_iou",
                    "unlabelled_frames"]:
            self.assertEqual(one[key], two[key], key)
        self.assertEqual(reports["eval_one_files"], reports["eval_two_files"])
        self.assertEqual(len(reports["eval_one_files"]), 16)
        self.assertFalse(any(".rank" in n for n in os.listdir(os.path.join(self.tmp, "eval_two"))))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--cvtocc", required=True)
    args, rest = ap.parse_known_args()
    BIN = os.path.abspath(args.cvtocc)
    unittest.main(argv=[sys.argv[0], *rest], verbosity=2)
