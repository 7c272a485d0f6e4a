"""The semantic gesture library: SeG-schema entries with G1 clips and gesture phase marks.

A library is a directory (gestures.jsonl + clips/NAME.npz, see gesture.library.model); the
built-in one, 40 gestures authored for the G1, ships in data/builtin/ and is rebuilt from its
keyframe data by `python -m gesture.library.authoring`. This package owns:

- entries and their phase marks (entry), the library and its file format (model),
- phase detection for clips without authored marks (phases),
- validation: joint limits, self-collision and a rollout in the sim (validation),
- a user's own clips (user_clips) and a user's own copy of SeG (seg_sheet reads its list,
  seg_names matches its files, seg_import imports it), made robot-ready (robot_ready) and never
  written inside the source tree (source_guard),
- the built-in gestures' authoring: partial poses (poses), hand-target IK (hand_ik) and the
  keyframe data reader (authoring); not imported here, they are tools for regenerating data.
"""

from gesture.library.entry import (
    CLIP_DIR,
    PHASE_NAMES,
    PHASE_SOURCES,
    GestureEntry,
    PhaseMarks,
    label_stem,
    normalize_label,
)
from gesture.library.errors import LibraryError
from gesture.library.model import BUILTIN_LIBRARY, METADATA_FILE, GestureLibrary, load_library
from gesture.library.phases import HandKinematics, detect_phases
from gesture.library.robot_ready import ReadyConfig, RobotReady, soft_limit
from gesture.library.seg_import import (
    ClipCheck,
    SegImport,
    SegPlan,
    check_import_target,
    import_seg,
    plan_seg_import,
)
from gesture.library.seg_names import match_clips, match_key, safe_stem
from gesture.library.seg_sheet import SegIssue, SegRow, read_seg_list
from gesture.library.source_guard import refuse_inside_source_tree, source_tree
from gesture.library.user_clips import add_clip, motion_from_file
from gesture.library.validation import (
    BUILTIN_VALIDATION,
    LIMIT_MARGIN,
    EntryReport,
    LibraryReport,
    ValidationOptions,
    validate_entry,
)

__all__ = [
    "BUILTIN_LIBRARY",
    "BUILTIN_VALIDATION",
    "CLIP_DIR",
    "LIMIT_MARGIN",
    "METADATA_FILE",
    "PHASE_NAMES",
    "PHASE_SOURCES",
    "ClipCheck",
    "EntryReport",
    "GestureEntry",
    "GestureLibrary",
    "HandKinematics",
    "LibraryError",
    "LibraryReport",
    "PhaseMarks",
    "ReadyConfig",
    "RobotReady",
    "SegImport",
    "SegIssue",
    "SegPlan",
    "SegRow",
    "ValidationOptions",
    "add_clip",
    "check_import_target",
    "detect_phases",
    "import_seg",
    "label_stem",
    "load_library",
    "match_clips",
    "match_key",
    "motion_from_file",
    "normalize_label",
    "plan_seg_import",
    "read_seg_list",
    "refuse_inside_source_tree",
    "safe_stem",
    "soft_limit",
    "source_tree",
    "validate_entry",
]
