"""A BERT encoder (MiniLM sentence embedder) in plain torch, read from a model directory.

The embedder the retriever uses is a 6-layer BERT with mean pooling and L2 normalization; this
module runs exactly that from the model directory's files (`config.json`, `model.safetensors`,
`tokenizer.json`, `1_Pooling/config.json`) with the fast `tokenizers` library, and gives the
same vectors as sentence-transformers (tests compare them) without its import, which takes
10-50 s (it pulls in most of transformers) and would delay the first reply of every chat.

Contract: `MiniLM(path)` raises ValueError for a model it does not implement (not BERT with
GELU, not absolute positions, not mean pooling); `tokenize` truncates to `max_tokens`;
`embed` gives unit sentence vectors and the last-layer wordpiece states.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class BertConfig:
    hidden: int
    layers: int
    heads: int
    intermediate: int
    eps: float
    max_positions: int

    @classmethod
    def read(cls, path: Path) -> BertConfig:
        c = json.loads(path.read_text())
        if c.get("model_type") != "bert" or c.get("hidden_act", "gelu") != "gelu":
            raise ValueError(f"{path}: not a BERT model with GELU activations")
        if c.get("position_embedding_type", "absolute") != "absolute":
            raise ValueError(f"{path}: only absolute position embeddings are supported")
        return cls(int(c["hidden_size"]), int(c["num_hidden_layers"]),
                   int(c["num_attention_heads"]), int(c["intermediate_size"]),
                   float(c.get("layer_norm_eps", 1e-12)),
                   int(c.get("max_position_embeddings", 512)))  # fmt: skip


@dataclass
class Batch:
    """Tokenized texts: ids, attention mask, special-token mask and character offsets."""

    ids: torch.Tensor  # (B, T) int64
    mask: torch.Tensor  # (B, T) bool
    special: np.ndarray  # (B, T) bool
    offsets: np.ndarray  # (B, T, 2)


class MiniLM:
    """Sentence embeddings (mean-pooled, unit length) and wordpiece states of a BERT directory."""

    def __init__(self, path: str | Path, max_tokens: int = 256):
        from safetensors.torch import load_file
        from tokenizers import Tokenizer

        self.path = Path(path)
        self.config = BertConfig.read(self.path / "config.json")
        pooling = self.path / "1_Pooling" / "config.json"
        if pooling.is_file() and not json.loads(pooling.read_text()).get(
                "pooling_mode_mean_tokens", False):  # fmt: skip
            raise ValueError(f"{pooling}: only mean pooling is supported")
        self.max_tokens = min(max_tokens, self.config.max_positions)
        self.tokenizer = Tokenizer.from_file(str(self.path / "tokenizer.json"))
        self.tokenizer.no_padding()
        self.tokenizer.enable_truncation(self.max_tokens)
        w = load_file(str(self.path / "model.safetensors"))
        self.w = {k.removeprefix("bert."): v.float() for k, v in w.items()}
        self.dim = self.config.hidden

    def tokenize(self, texts: list[str]) -> Batch:
        encs = self.tokenizer.encode_batch(texts)
        n = max(len(e.ids) for e in encs)
        ids = np.zeros((len(encs), n), np.int64)
        mask = np.zeros((len(encs), n), bool)
        special = np.ones((len(encs), n), bool)
        offsets = np.zeros((len(encs), n, 2), np.int64)
        for i, e in enumerate(encs):
            k = len(e.ids)
            ids[i, :k] = e.ids
            mask[i, :k] = True
            special[i, :k] = np.asarray(e.special_tokens_mask, bool)
            offsets[i, :k] = np.asarray(e.offsets, np.int64).reshape(k, 2)
        return Batch(torch.from_numpy(ids), torch.from_numpy(mask), special, offsets)

    @torch.inference_mode()
    def hidden_states(self, batch: Batch) -> torch.Tensor:
        """Last-layer states (B, T, H)."""
        w, cfg = self.w, self.config
        b, t = batch.ids.shape
        x = (w["embeddings.word_embeddings.weight"][batch.ids]
             + w["embeddings.position_embeddings.weight"][:t][None]
             + w["embeddings.token_type_embeddings.weight"][0][None, None])  # fmt: skip
        x = F.layer_norm(x, (cfg.hidden,), w["embeddings.LayerNorm.weight"],
                         w["embeddings.LayerNorm.bias"], cfg.eps)  # fmt: skip
        bias = torch.zeros(b, 1, 1, t)
        bias.masked_fill_(~batch.mask[:, None, None, :], torch.finfo(torch.float32).min)
        hd = cfg.hidden // cfg.heads
        for i in range(cfg.layers):
            p = f"encoder.layer.{i}."

            def lin(name: str, v: torch.Tensor) -> torch.Tensor:
                return F.linear(v, w[p + name + ".weight"], w[p + name + ".bias"])

            def heads(v: torch.Tensor) -> torch.Tensor:
                return v.view(b, t, cfg.heads, hd).transpose(1, 2)

            q = heads(lin("attention.self.query", x))
            k = heads(lin("attention.self.key", x))
            v = heads(lin("attention.self.value", x))
            att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(hd) + bias, dim=-1)
            ctx = (att @ v).transpose(1, 2).reshape(b, t, cfg.hidden)
            x = F.layer_norm(x + lin("attention.output.dense", ctx), (cfg.hidden,),
                             w[p + "attention.output.LayerNorm.weight"],
                             w[p + "attention.output.LayerNorm.bias"], cfg.eps)  # fmt: skip
            h = F.gelu(lin("intermediate.dense", x))
            x = F.layer_norm(x + lin("output.dense", h), (cfg.hidden,),
                             w[p + "output.LayerNorm.weight"], w[p + "output.LayerNorm.bias"],
                             cfg.eps)  # fmt: skip
        return x

    def embed(self, batch: Batch) -> tuple[np.ndarray, np.ndarray]:
        """(unit sentence vectors (B, H), wordpiece states (B, T, H)) of a tokenized batch."""
        hidden = self.hidden_states(batch)
        m = batch.mask[..., None].float()
        pooled = (hidden * m).sum(1) / m.sum(1).clamp(min=1e-9)
        vectors = F.normalize(pooled, dim=1)
        return vectors.numpy(), hidden.numpy()
