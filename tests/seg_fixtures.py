"""A fake SeG dataset written by the tests: the real sheet layout and SeG-named BVH files.

The SeG data itself may never be used (licence): these are the project's own skeletons and
motions, with file names in every spelling a user's copy of SeG has (see `NAMING_CASES`).
"""

import numpy as np

SEG_HEADER = ["Semantics-Aware Index", "Copyright Source", "Label", "Description",
              "Contextual Meaning", "Example"]  # fmt: skip


def bvh_text(right_raise_deg: np.ndarray, left_open_deg: np.ndarray, fps: float = 60.0) -> str:
    """A SeG-named skeleton (no fingers), Y-up, cm; zero pose is the T-pose, palms down.

    Each arm hangs 10 degrees out from the body (rotation about the forward axis z); the right
    arm swings forward by right_raise_deg (about its own y axis, applied first), the left arm
    out sideways by left_open_deg.
    """

    def joint(name, offset, body, indent):
        pad = "  " * indent
        return (f"{pad}JOINT {name}\n{pad}{{\n{pad}  OFFSET {offset}\n"
                f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation\n{body}{pad}}}\n")  # fmt: skip

    def end(offset, indent):
        pad = "  " * indent
        return f"{pad}End Site\n{pad}{{\n{pad}  OFFSET {offset}\n{pad}}}\n"

    def arm(side, s):
        wrist = joint(f"{side}Wrist", f"{25 * s} 0 0", end(f"{9 * s} 0 0", 6), 5)
        elbow = joint(f"{side}Elbow", f"{28 * s} 0 0", wrist, 4)
        shoulder = joint(f"{side}Shoulder", f"{15 * s} 0 0", elbow, 3)
        return joint(f"{side}Collar", f"{3 * s} 17 0", shoulder, 2)

    def leg(side, s):
        toe = joint(f"{side}Toe", "0 -7 12", end("0 0 5", 4), 3)
        ankle = joint(f"{side}Ankle", "0 -40 0", toe, 2)
        knee = joint(f"{side}Knee", "0 -42 0", ankle, 1)
        return joint(f"{side}Hip", f"{9 * s} -5 0", knee, 0)

    head = joint("Head", "0 10 0", end("0 15 0", 4), 3)
    neck = joint("Neck", "0 20 0", head, 2)
    chest2 = joint("Chest2", "0 15 0", neck + arm("Left", 1) + arm("Right", -1), 1)
    chest = joint("Chest", "0 10 0", chest2, 0)
    text = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n"
            "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
            + chest + leg("Left", 1) + leg("Right", -1) + "}\n")  # fmt: skip
    rows = []
    for up, out in zip(right_raise_deg, left_open_deg):
        values = [0, 90, 0, 0, 0, 0] + [0] * 12  # root, Chest, Chest2, Neck, Head
        values += [0, 0, 0, -80 + out, 0, 0, 0, 0, 0, 0, 0, 0]  # left collar..wrist
        values += [0, 0, 0, 80, 0, up, 0, 0, 0, 0, 0, 0]  # right collar..wrist
        values += [0] * 24  # legs
        rows.append(" ".join(f"{v:.3f}" for v in values))
    return (text + f"MOTION\nFrames: {len(rows)}\nFrame Time: {1 / fps:.6f}\n"
            + "\n".join(rows) + "\n")  # fmt: skip


def profile(seconds, moves, fps=60.0):
    """Minimum-jerk angle profile: moves = [(start s, end s, degrees added)]."""
    t = np.arange(round(seconds * fps) + 1) / fps
    out = np.zeros_like(t)
    for a, b, deg in moves:
        s = np.clip((t - a) / (b - a), 0, 1)
        out += deg * s**3 * (10 - 15 * s + 6 * s * s)
    return out


def write_seg(root, rows, files):
    """SeG_dataset/ with SeG_list.xlsx (two note rows, the header, rows) and bvh/ files."""
    import openpyxl

    seg = root / "SeG_dataset"
    (seg / "bvh").mkdir(parents=True)
    book = openpyxl.Workbook()
    sheet = book.active
    sheet.title = "sg_list"
    sheet.append(["Semantic Gesture list (fake, written by the g1talk tests)"])
    sheet.append(["Labels carry a [n] source mark."])
    sheet.append(SEG_HEADER)
    for row in rows:
        sheet.append(row)
    book.save(seg / "SeG_list.xlsx")
    for name, text in files.items():
        (seg / "bvh" / name).write_text(text)
    return seg


RAISE = profile(3.0, [(0.5, 1.0, 80.0), (2.0, 2.5, -80.0)])  # raise, hold 1 s, lower
STILL = np.zeros_like(RAISE)
OPEN = profile(3.0, [(0.6, 1.2, 60.0), (1.8, 2.4, -60.0)])
ROWS = [
    ["SA-001", "MOCCA", "ARM RAISE FORWARD [1]", "The right arm rises to the front.",
     "attention, look", "Look at this."],
    ["SA-002", "Other", "ARM OPEN SIDE [2]", "The left arm opens sideways.", "wide, open",
     "It is wide open."],
]  # fmt: skip


# Every spelling of a file name a user's copy of SeG has, against the sheet's labels.
NAMING_ROWS = [
    ["SA-101", "MOCCA", "EYE 'TELESCOPE' [3]", "A hand rings the eye.", "looking far", "Far out."],
    ["SA-102", "MOCCA", "THUMB, FOREFINGER AND LITTLE-FINGER RAISE", "Three fingers up.",
     "love, rock", "Rock on."],
    ["SA-103", "Other", "PALMS UP-HIGH [12]", "Both palms up, high.", "celebration", "Hooray!"],
    ["SA-104", "MOCCA", "ARMS WELCOME", "The arms open wide.", "welcome", "Come in!"],
    ["SA-105", "MOCCA", "FINGERS 'FIVE'", "Five fingers shown.", "five", "Five of them."],
    ["SA-106", "MOCCA", "HAND WAVE [1]", "The hand waves.", "greeting", "Hello!"],
    ["SA-107", "Other", "HAND WAVE [2]", "", "farewell", "Bye!"],
    ["SA-108", "MOCCA", "ARMS CROSS", "The arms cross.", "refusal", "No way."],  # no file
    ["SA-109", "MOCCA", None, "A row without a label.", "nothing", "-"],  # a bad row
]  # fmt: skip


def naming_files() -> dict[str, str]:
    """File name -> BVH text: quotes, commas, hyphen as underscore, no `-<k>`, a broken file,
    a file no label claims; two motions push the arms past their limits and into the body."""
    reach = bvh_text(RAISE * 2.4, OPEN * 1.8)  # arms far up and out: the joint limits
    inward = bvh_text(STILL, -OPEN * 0.6)  # the left arm swings into the body
    return {
        "EYE_'TELESCOPE'-1.bvh": bvh_text(RAISE, STILL),
        "THUMB,_FOREFINGER_AND_LITTLE-FINGER_RAISE-1.bvh": bvh_text(RAISE, STILL),
        "THUMB_FOREFINGER_AND_LITTLE_FINGER_RAISE-2.bvh": bvh_text(STILL, OPEN),
        "PALMS_UP_HIGH-1.bvh": reach,
        "PALMS_UP_HIGH-2.bvh": bvh_text(STILL, OPEN),
        "ARMS_WELCOME.bvh": bvh_text(STILL, OPEN),
        "FINGERS_FIVE-1.bvh": inward,
        "HAND_WAVE-1.bvh": bvh_text(RAISE, STILL),
        "HAND_WAVE-2.bvh": "HIERARCHY\nROOT Hips\n{\n",  # broken
        "MYSTERY_MOVE-1.bvh": bvh_text(RAISE, STILL),
    }
