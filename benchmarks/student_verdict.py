"""A distilled student against its teacher, camera by camera (issue #34, item 4's verdict).

    python benchmarks/student_verdict.py --student runs/distill-fast/export/student.safetensors \
        --data data/photo320v7

For each simulated camera's novel-shape test split of a ``tode synth`` set
(``test_novel_<camera>``), both networks are scored by ``tode eval``'s code
(:func:`tode.engine.evaluate.evaluate`, protocol ``transcg``, the network's depth
everywhere, masked metrics; the mask at each network's own calibrated threshold, pooled over
the split's scored pixels). The rule (:data:`RMSE_RATIO`, :data:`IOU_DROP`): the student's
masked RMSE within 5% of the teacher's and its mask IoU within 0.03 of the teacher's, on
every camera. The real D435 frame of ``../shared/real`` is scored through
``DepthCompleter`` (torch f32, policy ``replace``) as a check, not part of the verdict (one
frame). Accuracy only: the speed of the candidates is
``benchmarks/student_size.py``'s. Writes ``OUT/verdict.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from bench_report import ROOT, command_line, machine_line
from pretrained import D435, MM_PER_M, REAL, d435_mask, prob_mask_scores

from tode.data import open_dataset
from tode.data.io import read_depth_png_units, read_intrinsics, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy.modes import EXACT_MODE
from tode.engine.evaluate import evaluate, model_method
from tode.fileio import write_text_atomic
from tode.metrics import compute_metrics
from tode.models import load_checkpoint
from tode.pretrained import DEFAULT_PRETRAINED, checkpoint_path

CAMERAS = ("d435", "d415", "l515", "heuristic")
PROTOCOL = "transcg"
#: the student's masked RMSE may be at most this many times the teacher's, per camera
RMSE_RATIO = 1.05
#: and its pooled mask IoU at most this much below the teacher's
IOU_DROP = 0.03


def score(model: Any, dataset: Any) -> dict[str, float]:
    """Masked RMSE (metres) and pooled mask IoU of ``model`` on ``dataset``."""
    summary = evaluate(model_method(model), dataset, PROTOCOL, batch_size=8,
                       progress=False).summary
    return {"rmse": float(summary["rmse"]), "mask_iou": float(summary["mask_iou"]),
            "frames": int(summary["frames"])}


def real_d435(completer: DepthCompleter) -> dict[str, float]:
    """Masked RMSE (metres; the network's depth everywhere, policy ``replace``) and mask
    IoU at full size on the real D435 frame, its mask as benchmarks/pretrained.py takes it."""
    folder = REAL / D435
    raw_mm = read_depth_png_units(folder / "depth.png")
    gt_mm = read_depth_png_units(folder / "depth-gt.png")
    K, _ = read_intrinsics(folder / "intrinsics.json")
    done = completer.complete(read_rgb(folder / "rgb.png"), raw_mm, K=K,
                              depth_scale=MM_PER_M, policy="replace")
    mask = d435_mask(raw_mm, gt_mm)
    rmse = compute_metrics(done.depth, gt_mm.astype(np.float32) / MM_PER_M, mask,
                           PROTOCOL)["rmse"]
    return {"rmse": float(rmse), "mask_iou": prob_mask_scores(done.mask, mask)["mask_iou"]}


def verdict(student: dict[str, float], teacher: dict[str, float]) -> dict[str, Any]:
    """Whether ``student`` passes the rule against ``teacher`` on one split."""
    ratio = student["rmse"] / teacher["rmse"]
    drop = teacher["mask_iou"] - student["mask_iou"]
    return {"rmse_ratio": ratio, "iou_drop": drop,
            "passes": bool(ratio <= RMSE_RATIO and drop <= IOU_DROP)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--student", required=True, help="the student's checkpoint")
    parser.add_argument("--teacher", default=DEFAULT_PRETRAINED,
                        help=f"checkpoint or bundled name (default {DEFAULT_PRETRAINED})")
    parser.add_argument("--data", type=Path, required=True, help="a tode synth set")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/student_verdict")
    args = parser.parse_args()
    files = {"student": checkpoint_path(args.student), "teacher": checkpoint_path(args.teacher)}
    networks = {name: load_checkpoint(path).eval() for name, path in files.items()}
    preprocessing = networks["teacher"].preprocessing
    if networks["student"].preprocessing != preprocessing:
        parser.error("the student and the teacher read frames of different preprocessing")
    sets: dict[str, Any] = {}
    for camera in CAMERAS:
        split = f"test_novel_{camera}"
        dataset = open_dataset("transcg", args.data, split, preprocessing=preprocessing,
                               camera="d435", mask_policy="objects", limit_gt=False)
        sets[split] = {name: score(net, dataset) for name, net in networks.items()}
        sets[split]["verdict"] = verdict(sets[split]["student"], sets[split]["teacher"])
        print(f"{split}: {json.dumps(sets[split])}", flush=True)
    if (REAL / D435).is_dir():
        sets["real D435 (a check, not the verdict)"] = {
            name: real_d435(DepthCompleter.from_checkpoint(path, mode=EXACT_MODE.name))
            for name, path in files.items()}
    passes = all(sets[f"test_novel_{c}"]["verdict"]["passes"] for c in CAMERAS)
    record = {"command": command_line(), "machine": machine_line(),
              "student": args.student, "teacher": args.teacher,
              "rule": f"masked RMSE <= {RMSE_RATIO}x and mask IoU >= teacher - {IOU_DROP} "
                      "on every camera's test_novel split",
              "sets": sets, "passes": passes}
    args.out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out / "verdict.json", json.dumps(record, indent=1) + "\n")
    print(f"verdict: {'PASSES' if passes else 'FAILS'} ({args.out / 'verdict.json'})")


if __name__ == "__main__":
    main()
