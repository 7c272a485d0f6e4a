"""Skeleton presets: which joint of a BVH skeleton plays which body role.

A preset maps each role (hips, chest, upper arms, forearms, hands, thighs, shanks, feet, and
the optional spine, neck, head, collars, toes) to candidate joint names, the first present
winning. The built-in presets (SeG/MOCCA, LAFAN1, Mixamo-style for BEAT/ZEGGS, CMU) are TOML
files in `data/presets/`, in the same format as a user's preset file (`load_preset`); the one
that names most of a skeleton's joints is picked automatically (`detect_preset`).

Contract: `get_preset` returns a preset and a role -> joint index map holding every required
role, or raises `RetargetError` saying which joints are missing and what to pass instead.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from gesture.mocap.bvh import UNIT_SCALE, Skeleton
from gesture.mocap.config import RetargetError

REQUIRED_ROLES = (
    "hips", "chest",
    "l_upper_arm", "l_forearm", "l_hand", "r_upper_arm", "r_forearm", "r_hand",
    "l_thigh", "l_shank", "l_foot", "r_thigh", "r_shank", "r_foot",
)  # fmt: skip
OPTIONAL_ROLES = ("spine", "neck", "head", "l_collar", "r_collar", "l_toe", "r_toe")
ROLES = REQUIRED_ROLES + OPTIONAL_ROLES

PRESET_DIR = Path(__file__).parent / "data" / "presets"
# Detection order: on equal scores the earlier preset wins.
_BUILTIN_ORDER = ("seg", "lafan1", "mixamo", "cmu")


@dataclass(frozen=True)
class SkeletonPreset:
    """Which joint plays which role: role -> candidate joint names (first present wins).

    Names match case-insensitively and ignore a namespace prefix (`mixamorig:Hips` is `Hips`).
    `markers` are names typical of the skeleton family, used to break ties in auto-detection.
    """

    name: str
    joints: dict[str, tuple[str, ...]]
    markers: tuple[str, ...] = ()
    up: str = "auto"
    units: str | float = "auto"


def _norm(name: str) -> str:
    return name.rsplit(":", 1)[-1].strip().lower()


def _read_toml(path: Path) -> dict:
    if not path.is_file():
        raise RetargetError(f"preset file not found: {path}")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RetargetError(f"{path}: not valid TOML ({exc})") from None


def _parse_joints(path: Path, joints: object) -> dict[str, tuple[str, ...]]:
    if not isinstance(joints, dict) or not joints:
        raise RetargetError(f"{path}: needs a [joints] table mapping roles to joint names")
    unknown = [k for k in joints if k not in ROLES]
    if unknown:
        raise RetargetError(f"{path}: unknown role(s) {unknown}; roles are {', '.join(ROLES)}")
    missing = [r for r in REQUIRED_ROLES if r not in joints]
    if missing:
        raise RetargetError(f"{path}: [joints] lacks the required role(s) {', '.join(missing)}")
    parsed: dict[str, tuple[str, ...]] = {}
    for role, value in joints.items():
        names = (value,) if isinstance(value, str) else value
        if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
            raise RetargetError(f"{path}: joints.{role} must be a joint name or a list of names")
        parsed[role] = tuple(names)
    return parsed


def load_preset(path: str | Path) -> SkeletonPreset:
    """A preset from TOML: `[joints]` role = "JointName" (or a list), optional name/up/units.

    Example::

        name = "my_rig"
        up = "y"            # y, z or auto
        units = "cm"        # m, cm, mm, auto or metres per unit
        markers = ["spine_03"]  # optional: names that identify the family (auto-detection)
        [joints]
        hips = "pelvis"
        chest = "spine_03"
        l_upper_arm = "upperarm_l"
        ...
    """
    path = Path(path)
    data = _read_toml(path)
    joints = _parse_joints(path, data.get("joints"))
    up = data.get("up", "auto")
    if up not in ("auto", "y", "z"):
        raise RetargetError(f"{path}: up must be auto, y or z, got {up!r}")
    units = data.get("units", "auto")
    if not (units == "auto" or units in UNIT_SCALE or isinstance(units, (int, float))):
        raise RetargetError(f"{path}: units must be auto, m, cm, mm or a number, got {units!r}")
    markers = data.get("markers", [])
    if not isinstance(markers, list) or not all(isinstance(m, str) for m in markers):
        raise RetargetError(f"{path}: markers must be a list of joint names")
    return SkeletonPreset(str(data.get("name", path.stem)), joints, tuple(markers), up, units)


BUILTIN_PRESETS: dict[str, SkeletonPreset] = {
    name: load_preset(PRESET_DIR / f"{name}.toml") for name in _BUILTIN_ORDER
}


def resolve_roles(skeleton: Skeleton, preset: SkeletonPreset) -> tuple[dict[str, int], list[str]]:
    """(role -> joint index, required roles not found) for a skeleton under a preset."""
    index = {_norm(n): i for i, n in enumerate(skeleton.names) if not skeleton.is_end[i]}
    found: dict[str, int] = {}
    for role, names in preset.joints.items():
        for name in names:
            if _norm(name) in index:
                found[role] = index[_norm(name)]
                break
    missing = [r for r in REQUIRED_ROLES if r not in found]
    return found, missing


def detect_preset(skeleton: Skeleton, source: str = "") -> tuple[SkeletonPreset, dict[str, int]]:
    """The built-in preset that names the most of this skeleton's joints."""
    names = {_norm(n) for n in skeleton.names}
    best = None
    report = []
    for preset in BUILTIN_PRESETS.values():
        roles, missing = resolve_roles(skeleton, preset)
        if missing:
            report.append(f"{preset.name} lacks {', '.join(missing[:4])}")
            continue
        score = len(roles) + 2 * sum(_norm(m) in names for m in preset.markers)
        if best is None or score > best[0]:
            best = (score, preset, roles)
    if best is None:
        where = f"{source}: " if source else ""
        raise RetargetError(
            f"{where}cannot tell which skeleton this is ({'; '.join(report)}); pass --preset with "
            f"one of {', '.join(BUILTIN_PRESETS)} or a TOML file mapping roles to joint names"
        )
    return best[1], best[2]


def get_preset(
    preset: str | SkeletonPreset | None, skeleton: Skeleton, source: str = ""
) -> tuple[SkeletonPreset, dict[str, int]]:
    """(preset, roles) from a name, a TOML path, a preset object, or None (auto-detect)."""
    if preset is None:
        return detect_preset(skeleton, source)
    if isinstance(preset, str):
        if preset in BUILTIN_PRESETS:
            preset = BUILTIN_PRESETS[preset]
        elif preset.endswith(".toml") or Path(preset).is_file():
            preset = load_preset(preset)
        else:
            raise RetargetError(f"unknown preset {preset!r}: use one of "
                                f"{', '.join(BUILTIN_PRESETS)} or a .toml file")  # fmt: skip
    roles, missing = resolve_roles(skeleton, preset)
    if missing:
        wanted = ", ".join(f"{r}={'/'.join(preset.joints.get(r, ('?',)))}" for r in missing[:4])
        raise RetargetError(
            f"{source}: preset {preset.name} needs joints not in the file: {wanted}"
        )
    return preset, roles
