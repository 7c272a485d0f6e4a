"""The retargeting benchmark (`g1talk bench retarget`): quality and speed over BVH clips.

Clips are retargeted one after another in one process. fps = source frames retargeted per wall
second of the retarget calls (skeleton FK, targets, IK, post-processing and metrics), leaving out
the one-time model build and file parsing, the way GMR is timed; cpu_fps the same per second of
this process's CPU time, which tells how much of a low fps is other load on the machine. One
bad file never hides the numbers of the others: it is reported and counted in `failed`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from control.errors import UserError
from gesture.mocap.bvh import load_bvh
from gesture.mocap.config import RetargetConfig, RetargetError
from gesture.mocap.ik import warm_up_ik
from gesture.mocap.retarget import retarget_skeleton_motion

# The per-clip metrics the benchmark averages (RetargetMetrics.as_dict keys).
METRIC_KEYS = ("foot_slide_mm", "penetration_mm", "float_frames_pct",
               "self_collision_frames_pct", "limit_violations", "keybody_err_mm",
               "jitter")  # fmt: skip


def mean_metrics(metrics: list[dict]) -> dict:
    """The mean of each of METRIC_KEYS over clips' metrics, rounded to 3 decimals."""
    return {k: round(sum(m[k] for m in metrics) / len(metrics), 3) for k in METRIC_KEYS}


@dataclass(frozen=True)
class ClipResult:
    source: str
    frames: int
    preset: str
    metrics: dict


@dataclass
class RetargetBench:
    clips: list[ClipResult]
    metrics: dict


def run_retarget_bench(files: list[Path], config: RetargetConfig,
                       report: Callable[[str], None] = lambda line: None
                       ) -> RetargetBench:  # fmt: skip
    """Retarget `files` with `config`; `report` gets each file that failed."""
    warm_up_ik(config.upper_body)
    done: list[ClipResult] = []
    frames, wall, cpu, parse = 0, 0.0, 0.0, 0.0
    failed: list[str] = []
    for path in files:
        t0 = time.perf_counter()
        try:
            bvh = load_bvh(path)
            t1, c1 = time.perf_counter(), time.process_time()
            result = retarget_skeleton_motion(bvh, config)
        except UserError as exc:
            failed.append(str(exc))
            report(str(exc))
            continue
        wall += time.perf_counter() - t1
        cpu += time.process_time() - c1
        parse += t1 - t0
        frames += bvh.num_frames
        done.append(ClipResult(str(path), bvh.num_frames, result.preset, result.metrics.as_dict()))
    if not done:
        raise RetargetError(f"no clip could be retargeted: {failed[0]}")
    means = mean_metrics([d.metrics for d in done])
    metrics = {"clips": len(done), "frames": frames, "fps": round(frames / max(wall, 1e-9), 1),
               **means, "cpu_fps": round(frames / max(cpu, 1e-9), 1), "parse_s": round(parse, 3),
               "failed": len(failed),
               "mode": "upper_body" if config.upper_body else "full_body"}  # fmt: skip
    return RetargetBench(done, metrics)
