"""Prompt templates (plain text) read by agent/: persona and few-shot examples."""

from pathlib import Path

PROMPT_DIR = Path(__file__).parent


def read_prompt(name: str) -> str:
    """The text of prompts/<name>.txt, without trailing whitespace."""
    return (PROMPT_DIR / f"{name}.txt").read_text().strip()
