import pytest

from agent.llm import FALLBACK_REPLY, LLMConfig, LLMError, LocalLLM, clean_reply


@pytest.mark.parametrize(
    "raw, expected",
    [
        ("robot: Hello there! Nice to meet you.", "Hello there! Nice to meet you."),
        ("**Sure!** Check https://example.com or mail me@x.org.", "Sure! Check or mail."),
        ("- one\n- two\n- three", "one two three."),
        ("Dear friend, I am fine. Sincerely, G1", "I am fine. G1."),
        ("One. Two. Three. Four. Five.", "One. Two. Three."),
        ("I love robots 🤖🤖", "I love robots."),
        ("😀😀", FALLBACK_REPLY),
    ],
)
def test_clean_reply(raw, expected):
    assert clean_reply(raw) == expected


def test_clean_reply_caps_words():
    long = " ".join(["word"] * 80) + "."
    assert len(clean_reply(long).split()) <= 40


def test_missing_model_is_a_user_error(tmp_path):
    with pytest.raises(LLMError, match="not found"):
        LocalLLM(LLMConfig(model=tmp_path / "none.gguf"))


def test_default_model_answers_and_remembers():
    llm = LocalLLM(LLMConfig(max_tokens=12, memory_turns=2))
    for q in ("Hello!", "How are you?", "Bye!"):
        reply = llm.reply(q)
        assert reply and len(reply.split()) <= 40
    assert [u for u, _ in llm.conversation.turns] == ["How are you?", "Bye!"]
    assert llm.prompt("x").startswith(llm.prefix)  # the fixed prefix stays cacheable
