"""The one exception family of lcvn-bench.

Library code raises these and never prints or exits; the CLI turns them into one line on stderr and
a non-zero exit code (see ``lcvn_bench.cli.main``). Anything that is not an ``LcvnError`` is a bug
and keeps its traceback.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# The exit codes of every ``lcvn-bench`` command (docs/cli.md prints this table; a test checks both agree).
EXIT_OK = 0
EXIT_BUG = 1
EXIT_USAGE = 2
EXIT_ENVIRONMENT = 3
EXIT_PARTIAL = 4
EXIT_INTERRUPTED = 130

EXIT_CODES: dict[int, str] = {
    EXIT_OK: "success",
    EXIT_BUG: "internal error: a bug, printed with its traceback (please report it)",
    EXIT_USAGE: "usage or input error: a bad option, a path of the wrong kind, an input rejected",
    EXIT_ENVIRONMENT: "environment problem: a missing optional package, model weights, server or token",
    EXIT_PARTIAL: "partly done: some items failed and are listed; everything else was written",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C); a re-run resumes from the finished parts",
}


class LcvnError(Exception):
    """Base of every error a user can cause and fix. ``exit_code`` is what the CLI returns."""

    exit_code = 1

    def __init__(self, message: str, *, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return f"{self.message} ({self.hint})" if self.hint else self.message


class UsageError(LcvnError):
    """Bad options or arguments, or an input path that does not exist."""

    exit_code = 2


class Interrupted(LcvnError):
    """The user pressed Ctrl-C; the message says what was interrupted and how to resume."""

    exit_code = EXIT_INTERRUPTED


class MissingDependencyError(LcvnError):
    """An optional package is not installed; the message names the extra to install."""

    exit_code = 3


class EnvironmentProblem(LcvnError):
    """Something outside the input is missing: model weights, a server, a token."""

    exit_code = 3


class SourceError(LcvnError):
    """A raw recording (bag, HDF5 file, folder) cannot be read or has the wrong layout."""

    exit_code = 2


class StoreError(LcvnError):
    """A table written by an earlier stage is missing, of another schema version, or corrupt."""

    exit_code = 2


class ConfigError(LcvnError):
    """A config file or option value is invalid."""

    exit_code = 2


@dataclass(frozen=True)
class Problem:
    """One problem found while validating a whole input (a file, a table, a submission)."""

    code: str  # stable machine-readable code, e.g. "E_JSON_INVALID"
    message: str  # what is wrong and how to fix it
    line: int | None = None  # 1-based line in the input file, where there is one
    record: str | None = None  # record id (episode id, trajectory id), where there is one
    path: str | None = None  # JSON path inside the record, e.g. "$.actions[3][2]"

    def render(self, source: str = "") -> str:
        where = source
        if self.line is not None:
            where += f":{self.line}"
        parts = [p for p in (where, self.record and f"id={self.record}", self.path) if p]
        prefix = " ".join(parts)
        return f"{prefix}: [{self.code}] {self.message}" if prefix else f"[{self.code}] {self.message}"


@dataclass
class ValidationFailed(LcvnError):
    """Whole-input validation found problems; all of them (up to a cap) are listed."""

    source: str
    problems: list[Problem] = field(default_factory=list)
    total: int = 0  # number of problems found, which may exceed len(problems) when capped

    exit_code = 2

    def __post_init__(self) -> None:
        self.total = max(self.total, len(self.problems))
        super().__init__(f"{self.source}: {self.total} problem(s) found")

    def __str__(self) -> str:
        lines = [f"{self.source}: input rejected, {self.total} problem(s):"]
        lines += ["  " + p.render(self.source) for p in self.problems]
        if self.total > len(self.problems):
            lines.append(f"  ... and {self.total - len(self.problems)} more")
        return "\n".join(lines)
