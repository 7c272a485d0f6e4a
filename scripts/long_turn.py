"""Peak memory and falls of `g1talk say` on a long unpunctuated text against a one-sentence turn.

    python scripts/long_turn.py [--words 600] [--out-dir long_turn]

The long text is the bundled demo's robot lines with every punctuation mark removed, repeated up
to the word count, so the speech stack gets no sentence ends to split at. Each turn runs in its
own `g1talk say` process; the peak resident memory of that process is sampled every 50 ms. The
last stdout line is a JSON object with both turns' figures.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import psutil
import yaml

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "agent" / "data" / "demo.yaml"
ONE_SENTENCE = "Hello, I am G1, and I am glad to meet you."


def unpunctuated_text(words: int) -> str:
    """The demo's robot lines, punctuation stripped, repeated to `words` words."""
    turns = yaml.safe_load(DEMO.read_text())["turns"]
    lines = [t["robot"] for t in turns if "robot" in t]
    pool = re.sub(r"[^\w\s']", " ", " ".join(lines)).lower().split()
    if not pool:
        raise SystemExit(f"{DEMO}: no robot lines")
    return " ".join(pool[i % len(pool)] for i in range(words))


def measure_say(text: str, out: Path) -> dict:
    """Run `g1talk say TEXT -o OUT` and sample its peak RSS; falls from its summary line."""
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "agent.cli", "say", text, "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    ps = psutil.Process(proc.pid)
    peak = 0
    while proc.poll() is None:
        try:
            peak = max(peak, ps.memory_info().rss)
        except psutil.NoSuchProcess:
            break
        time.sleep(0.05)
    output = proc.stdout.read()
    if proc.returncode != 0:
        raise SystemExit(f"g1talk say failed ({proc.returncode}):\n{output[-2000:]}")
    summary = re.findall(r"(\d+) turns, ([\d.]+) s, (\d+) falls", output)
    if not summary:
        raise SystemExit(f"no summary line in:\n{output[-2000:]}")
    _, seconds, falls = summary[-1]
    return {"words": len(text.split()), "session_s": float(seconds), "falls": int(falls),
            "peak_rss_gb": round(peak / 1e9, 3), "wall_s": round(time.monotonic() - t0, 1)}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--words", type=int, default=600, help="Words in the long text.")
    p.add_argument("--out-dir", type=Path, default=Path("long_turn"), help="Where the .rrd go.")
    args = p.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    short = measure_say(ONE_SENTENCE, args.out_dir / "one_sentence.rrd")
    print(f"one sentence: {short}", file=sys.stderr)
    long = measure_say(unpunctuated_text(args.words), args.out_dir / "long.rrd")
    print(f"long: {long}", file=sys.stderr)
    delta = round(long["peak_rss_gb"] - short["peak_rss_gb"], 3)
    print(json.dumps({"one_sentence": short, "long": long, "peak_rss_delta_gb": delta}))


if __name__ == "__main__":
    main()
