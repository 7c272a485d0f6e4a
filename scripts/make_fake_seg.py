"""Write the tests' fake SeG dataset (every file-naming case, a broken file, a bad row).

    python scripts/make_fake_seg.py OUT_DIR
    g1talk library import-seg OUT_DIR/SeG_dataset -o LIBRARY
    g1talk bench retrieval --library LIBRARY --cases OUT_DIR/cases.jsonl --json

The dataset is the project's own (tests/seg_fixtures.py): SeG's sheet layout and file naming
with generated motions, never SeG data, which may not be redistributed.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import json

from seg_fixtures import NAMING_ROWS, naming_files, write_seg

# Retrieval cases for the imported labels (quotes and commas in them) and two with no gesture.
CASES = [
    ("I can see the ships far away on the horizon.", "EYE 'TELESCOPE'"),
    ("Rock on, I love this band!", "THUMB, FOREFINGER AND LITTLE-FINGER RAISE"),
    ("We won, hooray, what a celebration!", "PALMS UP-HIGH"),
    ("Welcome, please come in and make yourself at home.", "ARMS WELCOME"),
    ("I have exactly five of them.", "FINGERS 'FIVE'"),
    ("Hello there, nice to see you!", "HAND WAVE"),
    ("The invoice is due on the third of the month.", "NONE"),
    ("My sister bought a new kettle.", "NONE"),
]


def main() -> None:
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    out = Path(sys.argv[1])
    print(write_seg(out, NAMING_ROWS, naming_files()))
    with (out / "cases.jsonl").open("w", encoding="utf-8") as f:
        for text, label in CASES:
            f.write(json.dumps({"text": text, "label": label}) + "\n")


if __name__ == "__main__":
    main()
