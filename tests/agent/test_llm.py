import pytest

from agent.app.llm import FALLBACK_REPLY, LLMConfig, LLMError, LocalLLM, clean_reply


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


@pytest.mark.slow
def test_default_model_answers_and_remembers():
    llm = LocalLLM(LLMConfig(max_tokens=12, memory_turns=2))
    for q in ("Hello!", "How are you?", "Bye!"):
        reply = llm.reply(q)
        assert reply and len(reply.split()) <= 40
    assert [u for u, _ in llm.conversation.turns] == ["Bye!"]  # past 2: back to the newest 1
    assert llm.prompt("x").startswith(llm.prefix)  # the fixed prefix stays cacheable


def test_clean_reply_drops_repeated_clauses_and_role_letters():
    assert clean_reply("A: Why, I'm sorry, I'm sorry, I'm sorry. I'm sorry. Yes!") == (
        "Why, I'm sorry. Yes!")
    assert clean_reply("I am a robot. I am a robot. I like tea.") == "I am a robot. I like tea."


def test_reply_ok_is_the_benchmark_rule():
    from agent.app.llm import reply_ok

    assert reply_ok("Hello! I am G1. Nice to meet you.")
    for bad in ("One. Two. Three. Four.", "**Hi** there", "Dear Sam, I am fine.",
                "Bonjour mon ami, comment allez vous aujourd hui?", "See https://x.org now.",
                FALLBACK_REPLY, "",
                " ".join(["word"] * 41) + "."):
        assert not reply_ok(bad), bad


@pytest.mark.slow
def test_transcript_style_prompt_keeps_a_fixed_prefix(monkeypatch):
    from agent.app import llm as llm_module

    class Fake:  # llama.cpp stand-in: records what would be evaluated
        metadata = {}

        def __init__(self, **kwargs):
            self.calls = []

        def create_completion(self, prompt, **kwargs):
            self.calls.append(prompt)
            return {"choices": [{"text": ""}]}

    import llama_cpp

    monkeypatch.setattr(llama_cpp, "Llama", Fake)
    gguf = llm_module.default_model_path()
    llm = LocalLLM(LLMConfig(model=gguf, style="transcript", memory_turns=1))
    assert llm.llm.calls == [llm.prefix]  # warmed: the prefix is in the KV cache at load
    llm.remember("Hi", "Hello there.")
    p = llm.prompt("How are you?")
    assert p.startswith(llm.prefix) and p.endswith("Person: Hi\nG1: Hello there.\n"
                                                   "Person: How are you?\nG1:")
    assert llm.stop == ["\n", "Person:"]


def test_memory_window_is_cut_in_blocks_so_prompts_extend_each_other():
    from agent.app.llm import Conversation

    c = Conversation()
    kept = []
    for k in range(7):
        c.add(f"q{k}", f"a{k}", keep=4)
        kept.append([u for u, _ in c.turns])
    assert kept[3] == ["q0", "q1", "q2", "q3"]
    assert kept[4] == ["q3", "q4"] and kept[6] == ["q3", "q4", "q5", "q6"]


@pytest.mark.slow
def test_a_repeated_reply_is_not_remembered(monkeypatch):
    import llama_cpp

    class Fake:
        metadata = {}

        def __init__(self, **kwargs):
            pass

        def create_completion(self, prompt, **kwargs):
            return {"choices": [{"text": ""}]}

    monkeypatch.setattr(llama_cpp, "Llama", Fake)
    from agent.app import llm as llm_module

    llm = LocalLLM(LLMConfig(model=llm_module.default_model_path(), style="transcript"))
    llm.remember("Hi", "I can help you with that.")
    llm.remember("Do you like music?", "I can help you with that!")
    llm.remember("Why?", FALLBACK_REPLY)
    assert [u for u, _ in llm.conversation.turns] == ["Hi"]
