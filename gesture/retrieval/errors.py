"""The one exception of the retrieval package.

Every input the retriever cannot use (the embedder, a paraphrase file, a cases file, the LLM
stage's GGUF, a configuration) raises `RetrievalError`, a `UserError`: the CLI prints its
message without a traceback.
"""

from __future__ import annotations

from control.errors import UserError


class RetrievalError(UserError):
    """A retrieval input that cannot be used (embedder, paraphrase file, cases file, LLM)."""
