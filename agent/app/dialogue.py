"""Dialogue files: scripted conversations for `g1talk run` and `g1talk demo`.

A dialogue is YAML, either a list of turns or a mapping with `turns:` and optional settings:

    title: Meeting G1            # optional, shown in the recording's first event
    pause: 0.8                   # optional: seconds the robot idles at rest between turns
    turns:
      - user: Hello! Who are you?          # the LLM answers this
      - robot: I am G1. Nice to meet you!  # said verbatim (reproducible shows)
      - robot: Let me show you a wave.
        pause: 1.5                         # optional: idle after this turn instead

Every schema problem raises DialogueError naming the file and the line ("demo.yaml:7: ...").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from control.errors import UserError

ROLES = ("user", "robot")
DEFAULT_PAUSE_S = 0.8
MAX_PAUSE_S = 30.0
_TOP_KEYS = ("title", "pause", "turns")
_TURN_KEYS = (*ROLES, "pause")


class DialogueError(UserError):
    """A dialogue file that cannot be read or does not follow the schema."""


@dataclass(frozen=True)
class Turn:
    role: str  # "user": the LLM answers; "robot": said verbatim
    text: str
    pause: float  # idle at rest after the turn, s
    line: int  # 1-based line in the file (0: not from a file)


@dataclass(frozen=True)
class Dialogue:
    turns: tuple[Turn, ...]
    title: str = ""
    path: Path | None = None

    @property
    def needs_llm(self) -> bool:
        return any(t.role == "user" for t in self.turns)


def load_dialogue(path: str | Path) -> Dialogue:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DialogueError(f"dialogue file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DialogueError(f"cannot read dialogue file {path}: {exc}") from None
    return parse_dialogue(text, path)


def parse_dialogue(text: str, path: str | Path | None = None) -> Dialogue:
    """Parse dialogue YAML text; `path` only names the file in errors."""
    where = str(path) if path is not None else "<dialogue>"
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 1
        raise DialogueError(f"{where}:{line}: not valid YAML ({exc.problem or exc})") from None
    except yaml.YAMLError as exc:
        raise DialogueError(f"{where}: not valid YAML ({exc})") from None
    if root is None:
        raise DialogueError(f"{where}:1: the dialogue is empty; write a list of turns such as "
                            "'- user: Hello!' or '- robot: Hi, I am G1.'")  # fmt: skip

    def err(node: yaml.Node, message: str) -> DialogueError:
        return DialogueError(f"{where}:{node.start_mark.line + 1}: {message}")

    title = ""
    pause = DEFAULT_PAUSE_S
    if isinstance(root, yaml.SequenceNode):
        turns_node = root
    elif isinstance(root, yaml.MappingNode):
        turns_node = None
        for key, value in root.value:
            name = _scalar(key)
            if name not in _TOP_KEYS:
                raise err(key, f"unknown key {name!r}; a dialogue has {', '.join(_TOP_KEYS)}")
            if name == "title":
                title = _text(value, err, "title")
            elif name == "pause":
                pause = _pause(value, err)
            else:
                turns_node = value
        if turns_node is None:
            raise err(root, "no 'turns:' list in the dialogue")
        if not isinstance(turns_node, yaml.SequenceNode):
            raise err(turns_node, "'turns' must be a list of '- user: ...' / '- robot: ...'")
    else:
        raise err(root, "a dialogue is a list of turns ('- user: ...' or '- robot: ...')")
    turns: list[Turn] = []
    for item in turns_node.value:
        if isinstance(item, yaml.ScalarNode):
            raise err(item, f"a turn must be 'user: text' or 'robot: text', got {item.value!r}")
        if not isinstance(item, yaml.MappingNode):
            raise err(item, "a turn must be a mapping 'user: text' or 'robot: text'")
        role = text_value = None
        turn_pause = pause
        for key, value in item.value:
            name = _scalar(key)
            if name not in _TURN_KEYS:
                raise err(key, f"unknown turn key {name!r}; a turn is 'user: text' or "
                          "'robot: text' (optionally with 'pause: seconds')")  # fmt: skip
            if name == "pause":
                turn_pause = _pause(value, err)
                continue
            if role is not None:
                raise err(key, f"one turn has both {role!r} and {name!r}; start a new '- ' item")
            role = name
            text_value = _text(value, err, name)
        if role is None:
            raise err(item, "a turn needs 'user: text' or 'robot: text'")
        turns.append(Turn(role, text_value, turn_pause, item.start_mark.line + 1))
    if not turns:
        raise err(turns_node, "the dialogue has no turns")
    return Dialogue(tuple(turns), title, Path(path) if path is not None else None)


def _scalar(node: yaml.Node) -> str:
    return str(node.value) if isinstance(node, yaml.ScalarNode) else "<not a name>"


def _text(node: yaml.Node, err, name: str) -> str:
    if not isinstance(node, yaml.ScalarNode) or node.tag.endswith((":null", ":bool")):
        raise err(node, f"'{name}:' needs text")
    value = " ".join(str(node.value).split())
    if not value:
        raise err(node, f"'{name}:' is empty")
    return value


def _pause(node: yaml.Node, err) -> float:
    try:
        value = float(node.value) if isinstance(node, yaml.ScalarNode) else None
    except ValueError:
        value = None
    if value is None or not 0.0 <= value <= MAX_PAUSE_S:
        raise err(node, f"'pause:' must be seconds in 0..{MAX_PAUSE_S:g}")
    return value
