"""The plain-torch MiniLM gives sentence-transformers' vectors from the same files."""

import numpy as np
import pytest

from gesture.retrieval import embedder_path
from gesture.retrieval.minilm import MiniLM

TEXTS = [
    "Hello there, it's great to meet you!",
    "I think this idea is really big.",
    "Ünïcode 日本語 — émoji 😀 and a very long word antidisestablishmentarianism",
    "a",
]


@pytest.fixture(scope="module")
def minilm():
    return MiniLM(embedder_path())


@pytest.mark.slow
def test_vectors_and_wordpieces_match_sentence_transformers(minilm):
    st = pytest.importorskip("sentence_transformers")
    ref = st.SentenceTransformer(str(embedder_path()), device="cpu")
    batch = minilm.tokenize(TEXTS)
    vectors, hidden = minilm.embed(batch)
    np.testing.assert_allclose(vectors, ref.encode(TEXTS, normalize_embeddings=True), atol=1e-5)
    enc = ref.tokenizer(TEXTS, padding=True, return_tensors="pt", return_offsets_mapping=True)
    np.testing.assert_array_equal(enc["input_ids"].numpy(), batch.ids.numpy())
    np.testing.assert_array_equal(enc["offset_mapping"].numpy(), batch.offsets)


@pytest.mark.slow
def test_padding_does_not_change_a_text_vector(minilm):
    alone, _ = minilm.embed(minilm.tokenize(TEXTS[3:]))
    together, _ = minilm.embed(minilm.tokenize(TEXTS))
    np.testing.assert_allclose(alone[0], together[3], atol=1e-5)
    assert np.allclose(np.linalg.norm(together, axis=1), 1.0, atol=1e-5)


@pytest.mark.slow
def test_long_input_is_truncated_to_the_position_table(minilm):
    batch = minilm.tokenize(["word " * 2000])
    assert batch.ids.shape[1] == minilm.max_tokens
    vectors, _ = minilm.embed(batch)
    assert np.all(np.isfinite(vectors))
