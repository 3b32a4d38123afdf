"""Settings of the review round trip: where the Label Studio server is, how tasks are built.

The token is a secret: it is kept out of ``repr``, out of the provenance recorded with tables and out
of every error message (``redact``). Both kinds of Label Studio token work: a legacy API token (40 hex
characters, sent as ``Authorization: Token ...``) and a personal access token (a JWT refresh token the
SDK exchanges for short-lived access tokens; see ``label_studio_sdk.tokens.client_ext``).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lcvn_bench.errors import ConfigError, EnvironmentProblem

#: Version of the labelling config; part of every task so a later config can tell old tasks apart.
LABEL_CONFIG_VERSION = "review_v1"

#: Environment variables, first match wins (the project's own name, then Label Studio's).
URL_ENV = ("LCVN_BENCH_LS_URL", "LABEL_STUDIO_URL")
TOKEN_ENV = ("LCVN_BENCH_LS_TOKEN", "LABEL_STUDIO_API_KEY")
ROOT_ENV = ("LCVN_BENCH_LS_ROOT", "LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT")
PROJECT_ENV = ("LCVN_BENCH_LS_PROJECT",)  # one review project per build, e.g. per dataset version

DEFAULT_PROJECT_TITLE = "lcvn-bench instruction review"


@dataclass(frozen=True)
class LabelStudioConfig:
    """How to reach the server and which project to use (created or reused by title)."""

    url: str
    token: str = field(repr=False)
    project_title: str = DEFAULT_PROJECT_TITLE
    timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if not re.match(r"^https?://", self.url):
            raise ConfigError(
                f"Label Studio URL '{self.url}' is not an http(s) URL",
                hint="pass e.g. --url http://127.0.0.1:8080 or set LCVN_BENCH_LS_URL",
            )
        if not self.token.strip():
            raise ConfigError("empty Label Studio token", hint="set LCVN_BENCH_LS_TOKEN or pass --token")

    @classmethod
    def from_env(
        cls,
        url: str | None = None,
        token: str | None = None,
        project_title: str | None = None,
        timeout_s: float | None = None,
    ) -> LabelStudioConfig:
        """Options first, then LCVN_BENCH_LS_URL / LABEL_STUDIO_URL, LCVN_BENCH_LS_TOKEN /
        LABEL_STUDIO_API_KEY and LCVN_BENCH_LS_PROJECT (the project title)."""
        url = url or _first_env(URL_ENV)
        token = token or _first_env(TOKEN_ENV)
        if not url:
            raise EnvironmentProblem(
                "no Label Studio URL",
                hint="pass --url or set LCVN_BENCH_LS_URL (scripts/labelstudio-server.sh start prints it)",
            )
        if not token:
            raise EnvironmentProblem(
                "no Label Studio token",
                hint="pass --token or set LCVN_BENCH_LS_TOKEN (Account & Settings -> Access Token in the UI)",
            )
        return cls(
            url=url.rstrip("/"),
            token=token.strip(),
            project_title=project_title or _first_env(PROJECT_ENV) or DEFAULT_PROJECT_TITLE,
            timeout_s=timeout_s if timeout_s is not None else 60.0,
        )

    def public(self) -> dict[str, Any]:
        """What may be recorded with an output: everything but the token."""
        return {"url": self.url, "project_title": self.project_title, "timeout_s": self.timeout_s}


@dataclass(frozen=True)
class TaskBuildConfig:
    """How review tasks are built from the tables."""

    max_frames: int = 16  # frames shown per sub-scene, evenly spaced, first and last always included
    frames_subdir: str = "lcvn-review"  # under the document root: <subdir>/<project slug>/<segment>/
    jpeg_quality: int = 90  # only used when a frame has to be re-encoded (never for valid JPEG input)

    def __post_init__(self) -> None:
        if self.max_frames < 2:
            raise ConfigError(f"max_frames must be at least 2 (got {self.max_frames})")
        if not self.frames_subdir or self.frames_subdir.startswith("/") or ".." in self.frames_subdir:
            raise ConfigError(f"frames_subdir '{self.frames_subdir}' must be a relative path without '..'")


def _first_env(names: tuple[str, ...]) -> str | None:
    for name in names:
        value = os.environ.get(name)
        if value:
            return value
    return None


def frames_root_from_env(root: str | Path | None = None) -> Path | None:
    """The local-files document root: the option, else LCVN_BENCH_LS_ROOT, else Label Studio's own."""
    value = str(root) if root else _first_env(ROOT_ENV)
    return Path(value) if value else None


def slug(text: str) -> str:
    """A file-name-safe form of a project title."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-._")
    return out or "project"


def label_config_path(version: str = LABEL_CONFIG_VERSION) -> Path:
    """The labelling config file: shipped in the wheel under lcvn_bench/_annotation, or the repo's
    annotation/labelstudio/ folder in a source checkout."""
    here = Path(__file__).resolve().parent.parent
    for base in (here / "_annotation", here.parent / "annotation"):
        p = base / "labelstudio" / f"{version}.xml"
        if p.is_file():
            return p
    raise EnvironmentProblem(
        f"labelling config '{version}.xml' not found under lcvn_bench/_annotation/labelstudio or "
        "annotation/labelstudio",
        hint="reinstall lcvn-bench (the config ships inside the package)",
    )


def label_config_xml(version: str = LABEL_CONFIG_VERSION) -> str:
    return label_config_path(version).read_text(encoding="utf-8")
