"""The errors speech raises: all are UserErrors, so the CLI prints them as one line (exit 2)."""

from __future__ import annotations

from control.errors import UserError


class TTSError(UserError):
    """Speech could not be produced from what the user gave."""


class NothingToSayError(TTSError, ValueError):
    """The text is empty or has no speakable words."""


class VoiceNotFoundError(TTSError, FileNotFoundError):
    """A piper voice file (or its .onnx.json config) is missing."""
