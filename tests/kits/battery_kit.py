"""Running the ``etswarm`` command in process for the batteries: argv in, (exit code, stderr)
out, with the placeholders of :mod:`battery_cases` filled in."""

from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass
from pathlib import Path

from battery_lines import DIR, FILE, RUN, SC

from etswarm.scenarios.commands.cli import main

#: a message names a fix when it says one of these
FIX_WORDS = ("e.g.", "give ", "use ", "add ", "remove", "choose", "did you mean", "see '",
             "write ", "fix ", "fewer", "smaller", "skip", "check ", "merge", "make ", "raise ",
             "end the sweep", "cap it", "--force", "one gain", "one vector", "must be",
             "must have", "should be", "allowed keys are", "expected", "rescale", "rebuild",
             "start some", "drop ", "pass ")


@dataclass(frozen=True)
class Places:
    """Real paths behind the placeholders."""

    file: Path
    dir: Path
    run: Path

    def fill(self, argv: list[str]) -> list[str]:
        out = []
        for a in argv:
            a = a.replace(FILE, str(self.file)).replace(DIR, str(self.dir))
            out.append(a.replace(RUN, str(self.run)).replace(SC, "paper-example-3"))
        return out


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``etswarm ARGV`` in this process: exit code, stdout, stderr (SystemExit caught; a
    warning, which the command would print on stderr, is added to stderr here)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:  # must not happen: main returns
            code = -1000 - int(exc.code or 0)
    quiet = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)
    shown = "".join(f"{w.category.__name__}: {w.message}\n" for w in caught
                    if not issubclass(w.category, quiet))     # what Python shows by default
    return code, out.getvalue(), err.getvalue() + shown


def one_line_error(code: int, err: str) -> str:
    """The single ``etswarm: error:`` line of a bad-input exit, or an AssertionError."""
    lines = err.splitlines()
    assert code == 2, f"exit code {code}, stderr {err!r}"
    assert len(lines) == 1, f"{len(lines)} lines on stderr: {err!r}"
    assert lines[0].startswith("etswarm: error: "), lines[0]
    assert "Traceback" not in err
    return lines[0]


def make_run_dir(out: Path, steps: int = 200) -> Path:
    """A real run directory (the swarm in process, virtual time) with its report."""
    from swarmkit import example3_problem

    from etswarm.agents.runner.inprocess import run_in_process
    from etswarm.agents.runner.runner import RunConfig
    from etswarm.scenarios.report.build import build_report, write_run_files

    run = run_in_process(example3_problem(steps), RunConfig(ready_timeout=5.0), out=out)
    report, bound = build_report(run)
    write_run_files(run, report, bound)
    return out

