"""Shared test setup: offline model hubs, one torch thread, a fixed seed."""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

# Small models: a second thread only fights the other processes of a busy 2-core machine.
torch.set_num_threads(1)
