"""Commands of the semantic-retrieval concern: `retrieve` and `bench retrieval`.

`g1talk retrieve "text"` prints each clause's shortlist and the turn's choices as tables.

`g1talk bench retrieval --cases FILE.jsonl [--library DIR] [--llm off|on] [--model PATH] --json`
runs every case `{"text", "label"}` (label: a library label or NONE) through the retriever as
one turn and prints one JSON object as its last stdout line; the protocol and every metric are
defined in `gesture.retrieval.bench`.

These commands parse flags, build the retriever and print; with `--llm on` and no `--model`
the LLM stage gets the agent's default GGUF (`agent.app.llm.default_model_path`).
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from agent.cli.output import print_metrics
from control.errors import UserError

console = Console(stderr=True)

_LIBRARY_HELP = "Gesture library directory (default: the built-in G1 library)."
_LLM_HELP = "off: embeddings only (default); on: a local GGUF chooses among the shortlist."
_MODEL_HELP = "GGUF for --llm on (default: the agent's default model, as for chat)."


class RetrievalCommandError(UserError):
    """A bad flag of a retrieval command."""


def _llm_flag(value: str) -> bool:
    value = value.strip().lower()
    if value not in ("on", "off"):
        raise RetrievalCommandError(f"--llm must be on or off, not {value!r}")
    return value == "on"


def _retriever(library, llm: str, model: Path | None, threshold: float | None,
               shortlist: int | None = None):  # fmt: skip
    """A retriever over `library` (a directory, None for the built-in, or a loaded library)."""
    from gesture.library import GestureLibrary, load_library
    from gesture.retrieval import GestureRetriever, RetrievalConfig

    use_llm = _llm_flag(llm)
    if model is not None and not use_llm:
        raise RetrievalCommandError("--model is the GGUF of the LLM stage: add --llm on")
    if threshold is not None and not -1.0 <= threshold <= 3.0:
        raise RetrievalCommandError(f"--threshold {threshold}: expected a similarity in [-1, 3]")
    if use_llm and model is None:
        from agent.app.llm import default_model_path

        model = default_model_path()
    changes: dict = {"llm": use_llm, "llm_model": model}
    if threshold is not None:
        changes["threshold"] = threshold
    if shortlist is not None:
        if shortlist < 1:
            raise RetrievalCommandError("--shortlist must be at least 1")
        changes["shortlist"] = shortlist
    lib = library if isinstance(library, GestureLibrary) else load_library(library)
    with console.status("loading the sentence embedder and the library index"):
        return GestureRetriever(lib, RetrievalConfig(**changes))


def retrieve(
    text: str = typer.Argument(..., help="The reply text to find gestures for."),
    library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP),
    llm: str = typer.Option("off", "--llm", help=_LLM_HELP),
    model: Path | None = typer.Option(None, "--model", help=_MODEL_HELP),
    threshold: float | None = typer.Option(None, "--threshold",
                                           help="Similarity below which a clause gets none."),
    shortlist: int = typer.Option(5, "--shortlist", help="Labels shown per clause."),
):  # fmt: skip
    """Show the gesture shortlist of each clause of TEXT and the gestures chosen."""
    r = _retriever(library, llm, model, threshold, shortlist)
    result = r.analyze(text)
    out = Console()
    if not result.clauses:
        out.print("no words in the text: no gestures")
        return
    for clause in result.clauses:
        table = Table(title=f"clause {clause.index + 1}: {clause.text!r}", title_justify="left")
        for col, justify in (("#", "right"), ("label", "left"), ("score", "right"),
                             ("similarity", "right"), ("lexical", "right"),
                             ("probe", "right"), ("best matching text", "left")):  # fmt: skip
            table.add_column(col, justify=justify, overflow="fold")
        for k, c in enumerate(clause.shortlist, 1):
            mark = "[bold green]" if c.label == clause.choice else ""
            end = "[/]" if mark else ""
            table.add_row(str(k), f"{mark}{c.label}{end}", f"{c.score:.3f}",
                          f"{c.similarity:.3f}", f"{c.lexical:.2f}", f"{c.probability:.2f}",
                          c.best_text)  # fmt: skip
        table.caption = f"→ {clause.choice or 'no gesture'} ({clause.reason})"
        out.print(table)
    chosen = Table(title=f"gestures (threshold {r.config.threshold:.2f}"
                   f"{', LLM ' + str(r.chooser.path.name) if r.chooser else ''})")  # fmt: skip
    for col in ("label", "clip", "anchor word", "word #", "time s", "score", "clause"):
        chosen.add_column(col, overflow="fold")
    for g in result.retrievals:
        chosen.add_row(g.label, g.entry_name, g.anchor_word, str(g.anchor_index),
                       f"{g.time:.2f}", f"{g.score:.3f}", g.clause)  # fmt: skip
    if not result.retrievals:
        chosen.add_row("none", "", "", "", "", "", "")
    out.print(chosen)


def bench_retrieval(
    cases: Path | None = typer.Option(None, "--cases",
                                      help="JSONL of {text, label} (default: the shipped set)."),
    library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP),
    llm: str = typer.Option("off", "--llm", help=_LLM_HELP),
    model: Path | None = typer.Option(None, "--model", help=_MODEL_HELP),
    threshold: float | None = typer.Option(None, "--threshold",
                                           help="Override the calibrated NONE threshold."),
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    show_misses: bool = typer.Option(False, "--misses", help="List the cases answered wrong."),
    split: str = typer.Option("test", "--split", help="With the shipped cases: the split of the "
                              "project's evaluation sets to report (calibration, validation, "
                              "test) under test_split."),
):  # fmt: skip
    """Top-1/top-5 retrieval, NONE precision, label variety and speed on a labelled set.

    With the shipped cases it also reports the project's evaluation sets on one split: plain
    conversation (none_recall_plain), lexical traps (none_recall_traps) and the labelled cases.
    """
    from gesture.library import load_library
    from gesture.retrieval import bench_metrics, eval_metrics, load_cases, misses, run_cases

    lib = load_library(library)
    rows = load_cases(cases, lib.labels)  # a bad file fails before the models load
    r = _retriever(lib, llm, model, threshold)
    with console.status(f"retrieving {len(rows)} cases"):
        outcomes = run_cases(r, rows)
    metrics = bench_metrics(r, outcomes)
    if cases is None and library is None:
        with console.status(f"retrieving the evaluation sets' {split} split"):
            held_out = eval_metrics(r, split)
        metrics.update(none_recall_plain=held_out["none_recall_plain"],
                       none_recall_traps=held_out["none_recall_traps"], test_split=held_out)
    if show_misses:
        for o in misses(outcomes):
            console.print(f"line {o.case.line}: {o.case.text!r}: {o.case.label} -> "
                          f"{o.predicted} (ranked {', '.join(o.ranked[:3])})")  # fmt: skip
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    app.command()(retrieve)
    bench.command("retrieval")(bench_retrieval)
