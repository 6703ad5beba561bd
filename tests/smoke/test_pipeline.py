#!/usr/bin/env python3
"""Smoke test of the whole pipeline through the cvtocc binary (ctest label `smoke`).

On a small synthetic dataset: trains tiny CVT-Occ for a few dozen steps and checks that the loss falls; kills a
second run mid-way (SIGKILL after a step) and resumes it from its checkpoint, checking that the resumed losses
equal the uninterrupted run's exactly; evaluates the model and a prediction folder; streams one scene with
`infer`; renders; checks that `--device cpu` trains and evaluates bit for bit as the default does and that
`--device cuda` on a CPU-only build is one clear error; and checks that bad inputs (missing checkpoint, mismatched config, corrupt prediction file)
fail with one line naming the file. Standard library only.
"""
import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import unittest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG = os.path.join(ROOT, "configs", "tiny", "cvtocc.yaml")
WOTSA = os.path.join(ROOT, "configs", "tiny", "bevformer_wotsa.yaml")
SOLO = os.path.join(ROOT, "configs", "tiny", "solofusion.yaml")
BIN = None
STEPS = 24
# Epochs of 10 steps, so that the killed run of test_2 (after step 19, last checkpoint at step 16, mid-epoch 2)
# resumes across the epoch boundary at step 20 into a freshly shuffled epoch 3.
TRAIN_SET = ["--set", f"train.max_iters={STEPS}", "--set", "train.checkpoint_interval=8",
             "--set", "train.schedule.warmup_iters=4", "--set", "train.epoch_length=10"]


def run(*args, ok=True):
    p = subprocess.run([BIN, "--log-level", "warn", *args], capture_output=True, text=True)
    if ok and p.returncode != 0:
        raise AssertionError(f"cvtocc {' '.join(args)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return p


def losses(work):
    with open(os.path.join(work, "train.jsonl")) as f:
        return {j["step"]: j["loss"] for j in map(json.loads, f)}


class Pipeline(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="cvtocc_smoke_")
        cls.data = os.path.join(cls.tmp, "data")
        run("synth", "--preset", "tiny", "--out", cls.data, "--scenes", "3", "--frames", "12")
        cls.work = os.path.join(cls.tmp, "train")
        run("train", "--config", CONFIG, "--data", cls.data, "--work-dir", cls.work, *TRAIN_SET)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_1_loss_falls_and_outputs_exist(self):
        l = losses(self.work)
        self.assertEqual(sorted(l), list(range(1, STEPS + 1)))
        first, last = sum(l[s] for s in range(1, 7)) / 6, sum(l[s] for s in range(STEPS - 5, STEPS + 1)) / 6
        self.assertLess(last, 0.8 * first, f"loss {first:.2f} -> {last:.2f}")
        for name in ["config.yaml", "model.safetensors", "checkpoints/latest.safetensors", "checkpoints/epoch_001.safetensors"]:
            self.assertTrue(os.path.exists(os.path.join(self.work, name)), name)

    def test_2_killed_run_resumes_to_the_same_losses(self):
        work = os.path.join(self.tmp, "killed")
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET,
                "--abort-after-step", "19", ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertEqual(max(losses(work)), 19)  # it died after step 19; the last checkpoint is step 16
        run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET, "--resume")
        resumed, straight = losses(work), losses(self.work)
        self.assertEqual(sorted(resumed), list(range(1, STEPS + 1)))
        for s in range(1, STEPS + 1):
            self.assertEqual(resumed[s], straight[s], f"step {s}")
        # The resumed part crossed an epoch boundary: steps 17-20 in epoch 2, 21-24 in epoch 3.
        with open(os.path.join(work, "train.jsonl")) as f:
            epoch_of = {j["step"]: j["epoch"] for j in map(json.loads, f)}
        self.assertEqual([epoch_of[s] for s in (17, 20, 21, 24)], [2, 2, 3, 3])

    def test_2b_sigterm_saves_a_checkpoint_and_the_resumed_run_is_bit_identical(self):
        straight = losses(self.work)
        # SIGTERM raised right after step 13 (mid-epoch 2): the run checkpoints that step and exits with 75.
        work = os.path.join(self.tmp, "preempted")
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET,
                "--abort-after-step", "13", "--abort-signal", "TERM", ok=False)
        self.assertEqual(p.returncode, 75, p.stderr)
        last = p.stderr.strip().splitlines()[-1]
        self.assertTrue(last.startswith("cvtocc: stopped: "), last)
        self.assertIn("stopped by SIGTERM after step 13 of 24", last)
        self.assertIn("--resume", last)
        self.assertEqual(max(losses(work)), 13)
        run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET, "--resume")
        self.assertEqual(losses(work), straight)
        # Stopped right before a frame without history, whose step gives the refinement no gradient: the resumed
        # run still updates those parameters (their zeroed gradients are optimizer state), as the straight run does.
        with open(os.path.join(self.work, "train.jsonl")) as f:
            history = {j["step"]: j["history_frames"] for j in map(json.loads, f)}
        free = [s for s in range(3, STEPS) if history[s] == 0 and history[s + 1] > 0]
        self.assertTrue(free, f"no step without history followed by one with: {history}")
        # The refinement had gradients before that step (else the straight run would skip it too).
        self.assertTrue(any(history[s] > 0 for s in range(1, free[0])), history)
        work = os.path.join(self.tmp, "preempted_before_no_history")
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET,
                "--abort-after-step", str(free[0] - 1), "--abort-signal", "TERM", ok=False)
        self.assertEqual(p.returncode, 75, p.stderr)
        run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET, "--resume")
        self.assertEqual(losses(work), straight)
        # A real SIGTERM from outside, at whatever point of a step it lands; meanwhile a second writer is refused.
        work = os.path.join(self.tmp, "preempted_outside")
        log = os.path.join(work, "train.jsonl")
        proc = subprocess.Popen([BIN, "--log-level", "warn", "train", "--config", CONFIG, "--data", self.data,
                                 "--work-dir", work, *TRAIN_SET], stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            if os.path.exists(log):
                with open(log) as f:
                    if len(f.read().splitlines()) >= 5:
                        break
            time.sleep(0.05)
        self.assertIsNone(proc.poll(), "the run ended before it could be stopped")
        second = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET, "--force",
                     ok=False)
        self.assertEqual(second.returncode, 1, second.stderr)
        self.assertIn(work + ": another process is writing this folder (host ", second.stderr)
        self.assertIn(f"pid {proc.pid}, train", second.stderr)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        self.assertEqual(proc.returncode, 75, err)
        stopped_at = max(losses(work))
        self.assertLess(stopped_at, STEPS)
        self.assertIn(f"after step {stopped_at} of {STEPS}", err)
        run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET, "--resume")
        self.assertEqual(losses(work), straight)
        self.assertFalse(os.path.exists(os.path.join(self.tmp, ".preempted_outside.cvtocc-lock")))

    def test_3_eval_infer_render(self):
        out = os.path.join(self.tmp, "eval")
        run("eval", "--config", CONFIG, "--data", self.data, "--ckpt", os.path.join(self.work, "model.safetensors"),
            "--out", out, "--save-predictions")
        with open(os.path.join(out, "report.json")) as f:
            report = json.load(f)
        for key in ["miou", "miou_nonfree", "per_class_iou", "confusion_matrix", "mask_policy", "splits", "config",
                    "checkpoint", "cvtocc_version"]:
            self.assertIn(key, report)
        self.assertEqual(len(report["confusion_matrix"]), 16)
        # The same predictions scored from the folder give the same matrix.
        out2 = os.path.join(self.tmp, "eval_dir")
        run("eval", "--data", self.data, "--pred-dir", os.path.join(out, "predictions"), "--out", out2)
        with open(os.path.join(out2, "report.json")) as f:
            self.assertEqual(json.load(f)["confusion_matrix"], report["confusion_matrix"])
        infer = os.path.join(self.tmp, "infer")
        scene = report["splits"]["speed"]["slow"]["scenes"] + report["splits"]["speed"]["fast"]["scenes"]
        run("infer", "--config", CONFIG, "--data", self.data, "--ckpt",
            os.path.join(self.work, "checkpoints", "latest.safetensors"), "--out", infer, "--scene", scene[0]["scene"])
        with open(os.path.join(infer, "latency.jsonl")) as f:
            self.assertEqual(len(f.readlines()), 12)
        self.assertTrue(os.path.exists(os.path.join(infer, scene[0]["scene"], "011.npz")))
        pics = os.path.join(self.tmp, "render")
        run("render", "--data", self.data, "--pred-dir", os.path.join(out, "predictions"), "--log",
            os.path.join(self.work, "train.jsonl"), "--out", pics)
        names = os.listdir(pics)
        for prefix in ["bev_", "voxels_", "cameras_", "training_curves"]:
            self.assertTrue(any(n.startswith(prefix) and n.endswith(".png") for n in names), prefix)

    def test_3b_decision_sweep_and_logit_adjustment(self):
        ckpt = os.path.join(self.work, "model.safetensors")

        def report(out, *extra):
            run("eval", "--config", CONFIG, "--data", self.data, "--ckpt", ckpt, "--out", out, *extra)
            with open(os.path.join(out, "report.json")) as f:
                return json.load(f)
        plain = report(os.path.join(self.tmp, "dec_plain"), "--decision-sweep", "0,1")
        self.assertEqual(plain["decision"]["logit_adjustment"], 0)
        self.assertEqual(plain["decision"]["offsets"], [])
        sweep = {row["logit_adjustment"]: row for row in plain["decision_sweep"]}
        self.assertEqual(sorted(sweep), [0, 1])
        # tau = 0 in the sweep is the plain decision; the config's tau = 1 is the sweep's tau = 1.
        self.assertEqual(sweep[0]["confusion_matrix"], plain["confusion_matrix"])
        adjusted = report(os.path.join(self.tmp, "dec_one"), "--set", "eval.logit_adjustment=1")
        self.assertEqual(adjusted["confusion_matrix"], sweep[1]["confusion_matrix"])
        self.assertNotEqual(adjusted["confusion_matrix"], plain["confusion_matrix"])
        weights = adjusted["decision"]["class_weights"]  # fitted to the train split (class_weight_power)
        self.assertEqual(len(weights), 16)
        self.assertEqual(weights[15], 1.0)
        for w, o in zip(weights, adjusted["decision"]["offsets"]):
            self.assertAlmostEqual(o, math.log(w), places=12)
        with open(os.path.join(self.tmp, "dec_one", "report.md")) as f:
            self.assertIn("eval.logit_adjustment", f.read())
        p = run("eval", "--data", self.data, "--pred-dir", os.path.join(self.tmp, "eval", "predictions"),
                "--out", os.path.join(self.tmp, "dec_bad"), "--decision-sweep", "1", ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertEqual(len(p.stderr.strip().splitlines()), 1, p.stderr)
        self.assertIn("--decision-sweep", p.stderr)

    def test_3c_history_ablations_and_the_history_evidence(self):
        ckpt = os.path.join(self.work, "model.safetensors")
        reports = {}
        for h in ["frames", "copies", "none"]:
            out = os.path.join(self.tmp, "hist_" + h)
            run("eval", "--config", CONFIG, "--data", self.data, "--ckpt", ckpt, "--out", out, "--no-rayiou",
                "--history", h)
            with open(os.path.join(out, "report.json")) as f:
                reports[h] = json.load(f)
            self.assertEqual(reports[h]["history"]["ablation"], h)
        # The protocol is the default.
        with open(os.path.join(self.tmp, "eval", "report.json")) as f:
            self.assertEqual(json.load(f)["confusion_matrix"], reports["frames"]["confusion_matrix"])
        # The smoke world has one val scene: no other scene to shuffle from, said in one line.
        p = run("eval", "--config", CONFIG, "--data", self.data, "--ckpt", ckpt, "--out",
                os.path.join(self.tmp, "hist_shuffled"), "--history", "shuffled", ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertEqual(len(p.stderr.strip().splitlines()), 1, p.stderr)
        self.assertIn("shuffled", p.stderr)
        self.assertFalse(os.path.exists(os.path.join(self.tmp, "hist_shuffled", "report.json")))
        # The history evidence: a row per test offset, AUCs in [0, 1], the JSON beside the table.
        js = os.path.join(self.tmp, "evidence.json")
        p = run("inspect-history", "--config", CONFIG, "--data", self.data, "--ckpt", ckpt, "--json", js)
        self.assertIn("| offset |", p.stdout)
        with open(js) as f:
            evidence = json.load(f)
        self.assertGreater(evidence["frames"], 0)
        self.assertGreater(len(evidence["rows"]), 0)
        for row in evidence["rows"]:
            self.assertGreater(row["occupied"] + row["free"], 0)
            self.assertGreaterEqual(row["auc"], 0.0)
            self.assertLessEqual(row["auc"], 1.0)

    def test_4_bad_inputs_fail_with_one_line_naming_the_file(self):
        missing = os.path.join(self.tmp, "nope.safetensors")
        p = run("eval", "--config", CONFIG, "--data", self.data, "--ckpt", missing, "--out",
                os.path.join(self.tmp, "bad1"), ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertIn(missing, p.stderr)
        self.assertEqual(len(p.stderr.strip().splitlines()), 1, p.stderr)
        ckpt = os.path.join(self.work, "model.safetensors")
        p = run("eval", "--config", WOTSA, "--data", self.data, "--ckpt", ckpt, "--out", os.path.join(self.tmp, "bad2"), ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertIn(ckpt, p.stderr)
        self.assertIn("costvolume", p.stderr)  # the unknown tensors are listed
        pred = os.path.join(self.tmp, "bad_pred")
        run("baseline", "--data", self.data, "--out", pred)
        victim = sorted(os.path.join(dp, f) for dp, _, fs in os.walk(pred) for f in fs)[0]
        with open(victim, "wb") as f:
            f.write(b"PK\x03\x04 truncated")
        p = run("eval", "--data", self.data, "--pred-dir", pred, "--out", os.path.join(self.tmp, "bad3"), ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertIn(victim, p.stderr)
        self.assertFalse(os.path.exists(os.path.join(self.tmp, "bad3", "report.json")))
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", os.path.join(self.tmp, "fresh"),
                "--resume", ok=False)
        self.assertNotEqual(p.returncode, 0)
        self.assertIn("latest.safetensors", p.stderr)

    def test_4b_data_that_contradicts_its_manifest_stops_every_reader(self):
        # A copy of the dataset whose first val frame has an image of another size than the manifest says, and one
        # whose label file has another shape than the grid: each command that reads them stops with one line
        # naming the file, at the point of reading (inspect-data --check stays the exhaustive pass).
        import struct
        import zlib
        with open(os.path.join(self.data, "manifest.json")) as f:
            manifest = json.load(f)
        val = [s for s in manifest["scenes"] if s["split"] == "val"][0]
        frame = val["frames"][0]
        ckpt = os.path.join(self.work, "model.safetensors")

        def png(w, h):
            raw = b"".join(b"\x00" + b"\x80" * (3 * w) for _ in range(h))
            def chunk(t, d):
                return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
            return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) +
                    chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))

        small = os.path.join(self.tmp, "data_small_image")
        shutil.copytree(self.data, small)
        image = os.path.join(small, frame["cameras"][0]["image"])
        with open(image, "wb") as f:
            f.write(png(40, 24))
        wrong_grid = os.path.join(self.tmp, "data_wrong_label")
        shutil.copytree(self.data, wrong_grid)
        label = os.path.join(wrong_grid, frame["label"])
        other = os.path.join(wrong_grid, [s for s in manifest["scenes"] if s["split"] == "train"][0]["frames"][0]["label"])
        import ast
        import zipfile

        def one_row_short(npy):  # the .npy with its first axis one shorter (standard library only)
            hlen = struct.unpack("<H", npy[8:10])[0] if npy[6] == 1 else struct.unpack("<I", npy[8:12])[0]
            start = 10 if npy[6] == 1 else 12
            header = ast.literal_eval(npy[start:start + hlen].decode("latin1"))
            shape = header["shape"]
            row = len(npy[start + hlen:]) // shape[0]
            header["shape"] = (shape[0] - 1,) + tuple(shape[1:])
            text = repr(header).encode("latin1")
            text += b" " * ((64 - (start + len(text) + 1) % 64) % 64) + b"\n"
            head = npy[:6] + bytes([1, 0]) + struct.pack("<H", len(text)) + text
            return head + npy[start + hlen:start + hlen + row * (shape[0] - 1)]

        with zipfile.ZipFile(other) as zin, zipfile.ZipFile(label, "w") as zout:
            for name in zin.namelist():
                zout.writestr(name, one_row_short(zin.read(name)))
        scene = val["name"]
        for data, what in ((small, image + ": image is 40x24, the manifest says"), (wrong_grid, label)):
            commands = [
                ["eval", "--config", CONFIG, "--data", data, "--ckpt", ckpt, "--out", os.path.join(data + "_o", "e")],
                ["infer", "--config", CONFIG, "--data", data, "--ckpt", ckpt, "--scene", scene, "--out", os.path.join(data + "_o", "i")],
                ["inspect-history", "--config", CONFIG, "--data", data, "--ckpt", ckpt, "--max-frames", "2"],
            ]
            if data == wrong_grid:
                commands += [["view", "--data", data, "--scene", scene, "--out", os.path.join(data + "_o", "v")],
                             ["render", "--data", data, "--scene", scene, "--frame", str(frame["index"]), "--out", os.path.join(data + "_o", "r")]]
            for args in commands:
                p = run(*args, ok=False)
                self.assertEqual(p.returncode, 1, f"{args[0]} on {data}: {p.stderr}")
                lines = [l for l in p.stderr.strip().splitlines() if l.startswith("cvtocc: error:")]
                self.assertEqual(len(lines), 1, p.stderr)
                self.assertTrue(p.stderr.strip().splitlines()[-1].startswith("cvtocc: error:"), p.stderr)
                self.assertIn(what, lines[0], args[0])

    def test_5_work_folders_are_not_replaced_or_touched_by_a_failed_start(self):
        # A copy of the finished run of test_1, so that the other tests keep theirs.
        work = os.path.join(self.tmp, "earlier")
        shutil.copytree(self.work, work)
        def snapshot():
            out = {}
            for dp, _, fs in os.walk(work):
                for f in fs:
                    with open(os.path.join(dp, f), "rb") as fh:
                        out[os.path.relpath(os.path.join(dp, f), work)] = fh.read()
            return out
        before = snapshot()
        # A fresh run into it is refused without --force, with one line naming the folder.
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET, ok=False)
        self.assertEqual(p.returncode, 1)
        self.assertEqual(len(p.stderr.strip().splitlines()), 1, p.stderr)
        self.assertIn(work + ": holds an earlier training run", p.stderr)
        self.assertIn("--resume", p.stderr)
        self.assertEqual(snapshot(), before)
        # A resume whose checkpoint does not fit the config fails before config.yaml or the log are rewritten.
        p = run("train", "--config", WOTSA, "--data", self.data, "--work-dir", work, *TRAIN_SET, "--resume", ok=False)
        self.assertEqual(p.returncode, 1)
        self.assertIn("latest.safetensors", p.stderr)
        self.assertEqual(snapshot(), before)
        # --force and --resume exclude each other; --force starts afresh and leaves no earlier checkpoint behind.
        p = run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, "--force", "--resume", ok=False)
        self.assertEqual(p.returncode, 2)
        run("train", "--config", CONFIG, "--data", self.data, "--work-dir", work, "--force",
            "--set", "train.max_iters=2", "--set", "train.checkpoint_interval=0")
        self.assertEqual(sorted(losses(work)), [1, 2])
        self.assertEqual(sorted(os.listdir(os.path.join(work, "checkpoints"))), ["latest.safetensors"])

    def test_6_a_stream_that_fails_halfway_leaves_no_prediction_files(self):
        # A copy of the dataset whose val scene has a broken image in its last frame.
        data = os.path.join(self.tmp, "broken_data")
        shutil.copytree(self.data, data)
        with open(os.path.join(data, "manifest.json")) as f:
            manifest = json.load(f)
        scene = [s for s in manifest["scenes"] if s["split"] == "val"][0]
        image = os.path.join(data, scene["frames"][-1]["cameras"][0]["image"])
        with open(image, "wb") as f:
            f.write(b"\x89PNG broken")
        ckpt = os.path.join(self.work, "model.safetensors")
        for args, out in ((["infer", "--scene", scene["name"]], "infer_broken"),
                          (["eval", "--save-predictions"], "eval_broken")):
            out = os.path.join(self.tmp, out)
            p = run(args[0], "--config", CONFIG, "--data", data, "--ckpt", ckpt, "--out", out, *args[1:], ok=False)
            self.assertEqual(p.returncode, 1, p.stderr)
            lines = [l for l in p.stderr.strip().splitlines() if not l.startswith("stream [")]  # the progress bar
            self.assertEqual(len(lines), 1, p.stderr)
            self.assertIn(image + ": not a PNG or JPEG image", lines[0])
            written = [f for dp, _, fs in os.walk(out) for f in fs] if os.path.exists(out) else []
            self.assertEqual(written, [], f"{args[0]} left {written}")
            partial = [dp for dp, _, _ in os.walk(self.tmp) if "partial-" in os.path.basename(dp)]
            self.assertEqual(partial, [])


    def test_7_device_cpu_is_the_default_bit_for_bit_and_cuda_is_refused_on_a_cpu_build(self):
        work = os.path.join(self.tmp, "device_cpu")
        run("--device", "cpu", "train", "--config", CONFIG, "--data", self.data, "--work-dir", work, *TRAIN_SET)
        for name in ["model.safetensors", "checkpoints/latest.safetensors"]:
            with open(os.path.join(work, name), "rb") as a, open(os.path.join(self.work, name), "rb") as b:
                self.assertEqual(a.read(), b.read(), name)
        self.assertEqual(losses(work), losses(self.work))
        with open(os.path.join(work, "train.jsonl")) as f:
            self.assertEqual({j["device"] for j in map(json.loads, f)}, {"cpu"})
        ckpt = os.path.join(self.work, "model.safetensors")
        reports = []
        for flags, out in (([], "eval_default"), (["--device", "cpu"], "eval_cpu")):
            out = os.path.join(self.tmp, out)
            run(*flags, "eval", "--config", CONFIG, "--data", self.data, "--ckpt", ckpt, "--out", out, "--no-rayiou")
            with open(os.path.join(out, "report.json")) as f:
                reports.append(json.load(f))
        self.assertEqual(reports[0]["device"], "cpu")
        for key in ["miou", "per_class_iou", "confusion_matrix"]:
            self.assertEqual(reports[0][key], reports[1][key], key)
        version = run("--version").stdout
        self.assertIn("device: cpu (--device cpu)", version)
        if "CPU" in [l for l in version.splitlines() if l.startswith("LibTorch:")][0]:
            self.assertIn("device: cpu (--device auto)", run("--device", "auto", "--version").stdout)
            never = os.path.join(self.tmp, "never_cuda")
            for spec in ["cuda", "cuda:1"]:
                p = run("--device", spec, "train", "--config", CONFIG, "--data", self.data, "--work-dir", never, ok=False)
                self.assertEqual(p.returncode, 2, p.stderr)
                self.assertEqual(len(p.stderr.strip().splitlines()), 1, p.stderr)
                self.assertIn(f"--device {spec}: this cvtocc is built against LibTorch", p.stderr)
                self.assertIn("for the CPU only", p.stderr)
                self.assertFalse(os.path.exists(never))

    def test_8_solofusion_streams_resumes_mid_scene_and_evaluates(self):
        # Streaming: each epoch the first 10 frames of the scene-shuffled order, one frame per step, the history in
        # the network's state. The killed run's last checkpoint (step 16) is mid-scene: the resumed run continues
        # the scene from the checkpointed history and gives the uninterrupted run's losses exactly.
        straight = os.path.join(self.tmp, "solo")
        run("train", "--config", SOLO, "--data", self.data, "--work-dir", straight, *TRAIN_SET)
        with open(os.path.join(straight, "train.jsonl")) as f:
            lines = [json.loads(l) for l in f]
        self.assertEqual([l["step"] for l in lines], list(range(1, STEPS + 1)))
        # Frames in order within an epoch; the history fused from the second frame of a scene on.
        for a, b in zip(lines, lines[1:]):
            if a["epoch"] == b["epoch"]:
                self.assertEqual((b["scene"], b["frame"]), (a["scene"], a["frame"] + 1))
        self.assertEqual(lines[0]["history_frames"], 0)
        self.assertEqual(lines[1]["history_frames"], 6)
        killed = os.path.join(self.tmp, "solo_killed")
        p = run("train", "--config", SOLO, "--data", self.data, "--work-dir", killed, *TRAIN_SET,
                "--abort-after-step", "19", ok=False)
        self.assertNotEqual(p.returncode, 0)
        run("train", "--config", SOLO, "--data", self.data, "--work-dir", killed, *TRAIN_SET, "--resume")
        resumed, want = losses(killed), losses(straight)
        self.assertEqual(sorted(resumed), list(range(1, STEPS + 1)))
        for s in range(1, STEPS + 1):
            self.assertEqual(resumed[s], want[s], f"step {s}")
        out = os.path.join(self.tmp, "solo_eval")
        run("eval", "--config", SOLO, "--data", self.data, "--ckpt", os.path.join(straight, "model.safetensors"),
            "--out", out, "--no-rayiou")
        with open(os.path.join(out, "report.json")) as f:
            self.assertEqual(len(json.load(f)["confusion_matrix"]), 16)
        infer = os.path.join(self.tmp, "solo_infer")
        run("infer", "--config", SOLO, "--data", self.data, "--ckpt", os.path.join(straight, "model.safetensors"),
            "--out", infer)
        with open(os.path.join(infer, "latency.jsonl")) as f:
            self.assertGreaterEqual(len(f.readlines()), 12)

    def test_9_solofusion_trains_streams_in_turn_and_as_a_batch_and_resumes_exactly(self):
        # Two streams (data.temporal.streams=2), each its own history: one frame a step takes them in turn, each
        # stream's frames in order from a scene's first; two frames a step take both at once, and a run killed
        # mid-epoch resumes to the uninterrupted run's losses exactly.
        K = ["--set", "data.temporal.streams=2"]
        turns = os.path.join(self.tmp, "solo_streams")
        run("train", "--config", SOLO, "--data", self.data, "--work-dir", turns, *TRAIN_SET, *K)
        with open(os.path.join(turns, "train.jsonl")) as f:
            lines = [json.loads(l) for l in f]
        self.assertEqual([l["stream"] for l in lines[:6]], [0, 1, 0, 1, 0, 1])
        self.assertEqual([l["history_frames"] for l in lines[:4]], [0, 0, 6, 6])
        self.assertNotEqual(lines[0]["scene"], lines[1]["scene"])  # the streams start at different scenes
        last = {}
        for l in lines:
            key = (l["epoch"], l["stream"])
            if key in last:
                a = last[key]
                if l["scene"] == a["scene"]:
                    self.assertEqual(l["frame"], a["frame"] + 1)
                else:
                    self.assertEqual(l["frame"], 0)
            last[key] = l
        both = [*K, "--set", "train.samples_per_step=2"]
        straight = os.path.join(self.tmp, "solo_batch")
        run("train", "--config", SOLO, "--data", self.data, "--work-dir", straight, *TRAIN_SET, *both)
        killed = os.path.join(self.tmp, "solo_batch_killed")
        p = run("train", "--config", SOLO, "--data", self.data, "--work-dir", killed, *TRAIN_SET, *both,
                "--abort-after-step", "19", ok=False)
        self.assertNotEqual(p.returncode, 0)
        run("train", "--config", SOLO, "--data", self.data, "--work-dir", killed, *TRAIN_SET, *both, "--resume")
        resumed, want = losses(killed), losses(straight)
        self.assertEqual(sorted(want), list(range(1, STEPS + 1)))
        for s in range(1, STEPS + 1):
            self.assertEqual(resumed[s], want[s], f"step {s}")
        # A step of 3 frames cannot take distinct streams of 2: refused in one line.
        p = run("train", "--config", SOLO, "--data", self.data, "--work-dir", os.path.join(self.tmp, "solo_bad"),
                *TRAIN_SET, *K, "--set", "train.samples_per_step=3", ok=False)
        self.assertEqual(p.returncode, 1)
        self.assertIn("must divide data.temporal.streams", p.stderr.strip().splitlines()[-1])


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--cvtocc", required=True)
    args, rest = ap.parse_known_args()
    BIN = os.path.abspath(args.cvtocc)
    unittest.main(argv=[sys.argv[0], *rest], verbosity=2)
