"""Push an exported dataset folder to the Hugging Face Hub (``lcvn-bench push``).

What is uploaded is the export folder as built (``README.md`` card, ``data/*.parquet`` shards,
``export_report.json``, the blind test split's public ``test_tracks.json``); a folder holding
anything else, in particular the private test ground truth (``06_private``: manifests,
``*-full-*`` shards), is refused, so the leaderboard answers cannot be
published by accident.

Upload strategy (huggingface_hub's API, checked against the installed version):
- up to ``large_threshold_bytes``: one ``HfApi.upload_folder`` commit, with ``delete_patterns`` so
  shards of an earlier push that the new export no longer has are removed in the same commit;
- larger: if the client has ``upload_large_folder`` (huggingface_hub 0.25-1.x) it is used, since it
  is resumable (it keeps per-file state in the folder's ``.cache``) and commits in chunks; otherwise
  (huggingface_hub 2.x has no such method) files are committed in batches of about ``batch_bytes``
  with ``create_commit``, skipping every file whose SHA-256 the remote already has, so an
  interrupted push re-run uploads only what is missing; the card goes in the last commit.

The token comes from ``--token-file``, ``HF_TOKEN`` or the login saved by ``hf auth login``; it is
passed to the client and never printed, logged or put into an error message.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lcvn_bench import __version__
from lcvn_bench.errors import ConfigError, EnvironmentProblem, LcvnError, UsageError
from lcvn_bench.hashing import sha256_file
from lcvn_bench.optional import require
from lcvn_bench.redact import redact

ALLOWED_TOP = ("README.md", "export_report.json", "test_tracks.json", "data")  # tracks: public (blind split)


@dataclass(frozen=True)
class PushConfig:
    repo_id: str
    private: bool = True
    revision: str | None = None  # branch to push to (created from main when missing)
    create_pr: bool = False  # open a pull request instead of committing to the branch
    token_file: str | None = None
    endpoint: str | None = None  # None: huggingface_hub's default (HF_ENDPOINT or huggingface.co)
    large_threshold_bytes: int = 2 << 30
    batch_bytes: int = 1 << 30
    commit_message: str = f"Upload LCVN dataset (lcvn-bench {__version__})"

    def __post_init__(self) -> None:
        parts = self.repo_id.split("/")
        if len(parts) != 2 or not all(parts) or any(c.isspace() for c in self.repo_id):
            raise UsageError(f"--repo-id '{self.repo_id}' is not ORG/NAME")
        if self.create_pr and self.revision not in (None, "main"):
            # the Hub opens pull requests against the default branch only (huggingface_hub refuses
            # the pair with a ValueError after the repo exists): refuse it before anything is done
            raise UsageError(
                f"--revision {self.revision} with --create-pr: the Hub opens pull requests against "
                "the default branch (main) only",
                hint=f"push to the branch with `--revision {self.revision}` alone, or open a pull "
                "request against main with `--create-pr` alone",
            )
        if self.batch_bytes < 1 or self.large_threshold_bytes < 0:
            raise ConfigError("batch_bytes must be positive and large_threshold_bytes non-negative")


@dataclass
class PushResult:
    repo_id: str
    url: str
    method: str  # "upload_folder", "upload_large_folder" or "batched"
    files: int
    bytes: int
    commits: int = 0
    skipped: int = 0  # files the remote already had (batched)
    pr_url: str | None = None
    revision: str | None = None
    deleted: list[str] = field(default_factory=list)


def resolve_token(token_file: str | Path | None = None) -> str:
    """The Hub token: ``--token-file`` if given, else what huggingface_hub itself uses (``HF_TOKEN``,
    then the token ``hf auth login`` saved under HF_HOME)."""
    if token_file is not None:
        p = Path(token_file)
        try:
            token = p.read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise UsageError(f"{p}: cannot read the token file ({exc.strerror})") from exc
        if not token:
            raise UsageError(f"{p}: the token file is empty")
        return token
    token = os.environ.get("HF_TOKEN", "").strip()
    if not token:
        from huggingface_hub import get_token

        token = (get_token() or "").strip()
    if not token:
        raise EnvironmentProblem(
            "no Hugging Face token",
            hint="run `hf auth login`, set HF_TOKEN, or pass --token-file FILE "
            "(a write token from hf.co/settings/tokens)",
        )
    return token


def dataset_files(dataset_dir: str | Path) -> list[Path]:
    """The files a push uploads; refuses a folder that is not a clean export."""
    d = Path(dataset_dir)
    if not (d / "README.md").is_file() or not list((d / "data").glob("*.parquet")):
        raise UsageError(
            f"{d}: not an exported dataset (README.md + data/*.parquet)", hint="run lcvn-bench export"
        )
    files = sorted(f for f in d.rglob("*") if f.is_file() and not f.relative_to(d).parts[0].startswith("."))
    for f in files:
        rel = f.relative_to(d)
        bad = rel.parts[0] not in ALLOWED_TOP or "manifest" in f.name or "-full-" in f.name
        if bad or (rel.parts[0] == "data" and f.suffix != ".parquet"):
            raise UsageError(
                f"{d}: refusing to push '{rel}': only README.md, export_report.json, test_tracks.json and "
                "data/*.parquet are published",
                hint="private ground truth (06_private) must never go to the Hub",
            )
    return files


@dataclass
class PushPlan:
    """What ``push`` would do, worked out offline (``--dry-run``)."""

    repo_id: str
    target: str  # "branch main", "branch v1" or "a pull request against main"
    files: list[tuple[str, int]]  # (path in the repo, bytes)
    splits: dict[str, list[str]]  # split -> the card's data files for it

    @property
    def bytes(self) -> int:
        return sum(n for _, n in self.files)

    def to_dict(self) -> dict[str, Any]:
        return {
            "repo_id": self.repo_id,
            "target": self.target,
            "files": [{"path": p, "bytes": n} for p, n in self.files],
            "bytes": self.bytes,
            "splits": self.splits,
        }


def check_card(dataset_dir: str | Path) -> dict[str, list[str]]:
    """Validate the card as ``datasets`` and the Hub read it, offline: its YAML front matter parses,
    names a default config, every split's data files exist, and every shard belongs to a split.
    Returns split -> data files."""
    from fnmatch import fnmatch

    d = Path(dataset_dir)
    hub = require("huggingface_hub", extra="hub", purpose="checking the dataset card")
    try:
        data = hub.DatasetCard.load(d / "README.md").data.to_dict()
    except Exception as exc:  # the card parser's errors (YAML, front matter): one line
        raise UsageError(
            f"{d / 'README.md'}: the card's YAML front matter does not parse ({str(exc).splitlines()[0]})",
            hint="re-run lcvn-bench export; do not edit the front matter by hand",
        ) from None
    configs = data.get("configs") or []
    default = next((c for c in configs if c.get("default") or c.get("config_name") == "default"), None)
    if default is None:
        raise UsageError(
            f"{d / 'README.md'}: the card names no default config", hint="re-run lcvn-bench export"
        )
    shards = sorted(f.relative_to(d).as_posix() for f in (d / "data").glob("*.parquet"))
    splits: dict[str, list[str]] = {}
    for entry in default.get("data_files") or []:
        patterns = entry["path"] if isinstance(entry["path"], list) else [entry["path"]]
        files = [f for f in shards if any(fnmatch(f, pat) for pat in patterns)]
        if len(files) < len([p for p in patterns if "*" not in p]) or not files:
            missing = [p for p in patterns if not any(fnmatch(f, p) for f in shards)]
            raise UsageError(
                f"{d / 'README.md'}: split '{entry['split']}' names data files that are not in the "
                f"folder ({', '.join(missing)})",
                hint="re-run lcvn-bench export (the card and the shards are written together)",
            )
        splits[entry["split"]] = files
    orphans = sorted(set(shards) - {f for fs in splits.values() for f in fs})
    if orphans:
        raise UsageError(
            f"{d}: {len(orphans)} shard(s) belong to no split of the card (e.g. {orphans[0]})",
            hint="re-run lcvn-bench export, which replaces the whole folder",
        )
    return splits


def plan_push(dataset_dir: str | Path, config: PushConfig) -> PushPlan:
    """``push --dry-run``: the files a push would upload and where, the card checked; no network,
    no token."""
    d = Path(dataset_dir)
    files = dataset_files(d)
    splits = check_card(d)
    target = "a pull request against main" if config.create_pr else f"branch {config.revision or 'main'}"
    return PushPlan(
        config.repo_id, target, [(f.relative_to(d).as_posix(), f.stat().st_size) for f in files], splits
    )


def _batches(files: Iterable[tuple[Path, str]], limit: int) -> list[list[tuple[Path, str]]]:
    out: list[list[tuple[Path, str]]] = []
    cur: list[tuple[Path, str]] = []
    size = 0
    for f, rel in files:
        n = f.stat().st_size
        if cur and size + n > limit:
            out.append(cur)
            cur, size = [], 0
        cur.append((f, rel))
        size += n
    if cur:
        out.append(cur)
    return out


def push_dataset(
    dataset_dir: str | Path, config: PushConfig, *, api: Any = None, token: str | None = None
) -> PushResult:
    """Create the dataset repo if needed and upload the export folder (see the module doc)."""
    d = Path(dataset_dir)
    files = dataset_files(d)
    total = sum(f.stat().st_size for f in files)
    token = token if token is not None else resolve_token(config.token_file)
    if api is None:
        hub = require("huggingface_hub", extra="hub", purpose="lcvn-bench push")
        api = hub.HfApi(
            endpoint=config.endpoint, token=token, library_name="lcvn-bench", library_version=__version__
        )
    try:
        return _push(api, d, files, total, config)
    except LcvnError:
        raise
    except Exception as exc:  # the client's errors (HTTP, network): one line, token removed
        msg = redact(f"{type(exc).__name__}: {exc}", token).splitlines()[0][:400]
        raise EnvironmentProblem(
            f"push to {config.repo_id} failed: {msg}",
            hint="check the token's write access, the repo id and the network; re-running resumes",
        ) from None


def _push(api: Any, d: Path, files: list[Path], total: int, config: PushConfig) -> PushResult:
    repo = config.repo_id
    url = str(api.create_repo(repo, repo_type="dataset", private=config.private, exist_ok=True))
    if config.revision and not config.create_pr:
        api.create_branch(repo, branch=config.revision, repo_type="dataset", exist_ok=True)
    res = PushResult(repo, url, "upload_folder", len(files), total, revision=config.revision)
    if total <= config.large_threshold_bytes:
        info = api.upload_folder(
            repo_id=repo,
            folder_path=str(d),
            repo_type="dataset",
            revision=None if config.create_pr else config.revision,  # a PR's base is main
            create_pr=config.create_pr,
            commit_message=config.commit_message,
            allow_patterns=["README.md", "export_report.json", "test_tracks.json", "data/*.parquet"],
            delete_patterns=["data/*.parquet"],
        )
        res.commits = 1
        res.pr_url = getattr(info, "pr_url", None)
        return res
    if hasattr(api, "upload_large_folder") and not config.create_pr:
        res.method = "upload_large_folder"
        api.upload_large_folder(
            repo_id=repo,
            folder_path=str(d),
            repo_type="dataset",
            revision=config.revision,
            private=config.private,
            allow_patterns=["README.md", "export_report.json", "test_tracks.json", "data/*.parquet"],
        )
        return res
    return _push_batched(api, d, files, config, res)


def _push_batched(api: Any, d: Path, files: list[Path], config: PushConfig, res: PushResult) -> PushResult:
    hub = require("huggingface_hub", extra="hub", purpose="lcvn-bench push")
    res.method = "batched"
    repo, revision = config.repo_id, config.revision
    remote: dict[str, str | None] = {}
    for entry in api.list_repo_tree(
        repo, recursive=True, expand=True, revision=revision, repo_type="dataset"
    ):
        lfs = getattr(entry, "lfs", None)
        if hasattr(entry, "size"):
            remote[entry.path] = getattr(lfs, "sha256", None) if lfs is not None else None
    local = [(f, f.relative_to(d).as_posix()) for f in files]
    todo = []
    for f, rel in local:
        if rel != "README.md" and remote.get(rel) is not None and remote[rel] == sha256_file(f):
            res.skipped += 1
            continue
        todo.append((f, rel))
    data = [x for x in todo if x[1] != "README.md"]
    card = [x for x in todo if x[1] == "README.md"]
    stale = sorted(p for p in remote if p.startswith("data/") and p not in {r for _, r in local})
    batches = _batches(data, config.batch_bytes) or [[]]
    batches[-1] = batches[-1] + card  # the card last: it announces data that is all there
    target = revision
    for i, batch in enumerate(batches):
        ops: list[Any] = [
            hub.CommitOperationAdd(path_in_repo=rel, path_or_fileobj=str(f)) for f, rel in batch
        ]
        if i == len(batches) - 1:
            ops += [hub.CommitOperationDelete(path_in_repo=p) for p in stale]
            res.deleted = stale
        if not ops:
            continue
        first_pr = config.create_pr and res.pr_url is None
        info = api.create_commit(
            repo,
            ops,
            commit_message=f"{config.commit_message} ({i + 1}/{len(batches)})",
            repo_type="dataset",
            revision=target,
            create_pr=first_pr or None,
        )
        res.commits += 1
        if first_pr:
            res.pr_url = getattr(info, "pr_url", None)
            target = getattr(info, "pr_revision", None) or target
    return res
