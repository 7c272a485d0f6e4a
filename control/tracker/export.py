"""The MotionTracker as an ONNX file: the deployment artefact a robot computer runs.

`export_policy` writes the actor's mean (observation normalizer, MLP, and the mirror average
of a symmetric policy) as one ONNX graph `obs (1, OBS_DIM) float32 -> action (1, 29)`, with the
checkpoint's policy config in the model's metadata, and checks it: onnxruntime against torch
on the observations of a rollout (`max_abs_diff`, below 1e-5 or the export fails).
control.tracker.policy's `OnnxActor` runs such a file (`--checkpoint tracker.onnx`).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch import nn

from control.tracker.policy import (
    OBS_DIM,
    OBS_MIRROR_INDEX,
    OBS_MIRROR_SIGN,
    ActorCritic,
    TrackerController,
    TrackerError,
    mirror_action,
)

MAX_ABS_DIFF = 1e-5


class _ActorMean(nn.Module):
    def __init__(self, model: ActorCritic):
        super().__init__()
        self.model = model
        self.register_buffer("index", torch.as_tensor(OBS_MIRROR_INDEX))
        self.register_buffer("sign", torch.as_tensor(OBS_MIRROR_SIGN))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        m = self.model
        mean = m.actor(m.normalizer(obs))
        if m.config.symmetric:
            mirrored = obs[:, self.index] * self.sign
            mean = 0.5 * (mean + mirror_action(m.actor(m.normalizer(mirrored))))
        return mean


def export_policy(model: ActorCritic, path: str | Path, observations: np.ndarray) -> dict:
    """Write the ONNX actor and check it on `observations` (N, OBS_DIM); returns the check."""
    import onnx
    import onnxruntime

    path = Path(path)
    wrapper = _ActorMean(model).eval()
    example = torch.zeros(1, OBS_DIM)
    with torch.no_grad():
        torch.onnx.export(wrapper, (example,), str(path), input_names=["obs"],
                          output_names=["action"], opset_version=17, dynamo=False)  # fmt: skip
    proto = onnx.load(str(path))
    entry = proto.metadata_props.add()
    entry.key, entry.value = "g1talk_policy_config", json.dumps(asdict(model.config))
    onnx.save(proto, str(path))
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    obs = np.asarray(observations, np.float32)
    got = np.concatenate([session.run(None, {"obs": o[None]})[0] for o in obs])
    with torch.no_grad():
        want = model.act_mean(torch.from_numpy(obs)).numpy()
    diff = float(np.abs(got - want).max())
    if not diff < MAX_ABS_DIFF:
        path.unlink(missing_ok=True)
        raise TrackerError(f"the ONNX policy differs from torch by {diff:.2e} (limit {MAX_ABS_DIFF})")
    return {"onnx": str(path), "observations": len(obs), "max_abs_diff": diff}


def rollout_observations(model: ActorCritic, motion) -> np.ndarray:
    """The observations (N, OBS_DIM) the policy sees tracking `motion` in the sim."""
    from control.rollout import rollout
    from control.sim import G1Sim

    sim = G1Sim()
    controller = TrackerController(sim, model=model)
    seen: list[np.ndarray] = []
    act = controller.action

    def recording(ref):
        seen.append(controller.observation(ref))
        return act(ref)

    controller.action = recording
    rollout(motion, sim, controller)
    return np.stack(seen)
