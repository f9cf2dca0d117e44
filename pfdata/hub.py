"""Hugging Face hub access for datasets and models: cache first, one-line errors.

``download`` never touches the network when the requested revision is already in the local
cache (``local_files_only=True`` is tried first); offline (``HF_HUB_OFFLINE=1``) and not
cached gives one clear error instead of a retry loop. ``upload`` takes an injectable ``api``
(an ``HfApi``-like object) so tests can record what would be sent.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from pfdata.errors import PFError

REPO_TYPES = ("model", "dataset")
_HF_URL = re.compile(r"^hf://(?:(datasets|models)/)?(?P<repo>[^@]+?)(?:@(?P<rev>[^/]+))?/?$")


def check_repo_id(repo_id: str) -> str:
    """Return ``repo_id`` if it is a valid hub repo id (``name`` or ``org/name``), else raise."""
    from huggingface_hub.errors import HFValidationError
    from huggingface_hub.utils import validate_repo_id

    try:
        validate_repo_id(repo_id)
    except HFValidationError as exc:
        raise PFError(f"invalid hub repo id {repo_id!r}: {str(exc).splitlines()[0]}") from exc
    if ".." in repo_id or repo_id.startswith("/"):
        raise PFError(f"invalid hub repo id {repo_id!r}")
    return repo_id


def check_revision(revision: str | None) -> str | None:
    """A revision is a branch, tag or commit name: no path separators tricks, no spaces."""
    if revision is None:
        return None
    if not re.fullmatch(r"[A-Za-z0-9._\-/]{1,128}", revision) or ".." in revision or revision.startswith("/"):
        raise PFError(f"invalid hub revision {revision!r}")
    return revision


def parse_source(source: str) -> tuple[str, str | None]:
    """``"hf://datasets/org/name@rev"`` or ``"org/name"`` -> ``(repo_id, revision)``."""
    m = _HF_URL.match(source)
    if m:
        return check_repo_id(m.group("repo")), check_revision(m.group("rev"))
    repo, _, rev = source.partition("@")
    return check_repo_id(repo), check_revision(rev or None)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def is_offline() -> bool:
    """Whether ``HF_HUB_OFFLINE`` is set (read at call time, like huggingface_hub does at import)."""
    return os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on")


def download(
    repo_id: str,
    repo_type: str = "dataset",
    revision: str | None = None,
    allow_patterns: list[str] | None = None,
) -> Path:
    """The local snapshot folder of ``repo_id`` at ``revision`` (cache first)."""
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError

    if repo_type not in REPO_TYPES:
        raise PFError(f"repo_type must be one of {REPO_TYPES}, got {repo_type!r}")
    check_repo_id(repo_id)
    check_revision(revision)
    kwargs: dict[str, Any] = {"repo_id": repo_id, "repo_type": repo_type, "revision": revision}
    if allow_patterns:
        kwargs["allow_patterns"] = allow_patterns
    try:
        return Path(snapshot_download(local_files_only=True, **kwargs))
    except (LocalEntryNotFoundError, FileNotFoundError, OSError):
        pass
    where = f"{repo_type} {repo_id}" + (f"@{revision}" if revision else "")
    if is_offline():
        raise PFError(f"{where} is not in the local hub cache and HF_HUB_OFFLINE is set: run online once or pull it")
    try:
        return Path(snapshot_download(**kwargs))
    except Exception as exc:  # network, auth, missing repo: all one line for the user
        raise PFError(f"cannot download {where}: {_first_line(exc)}") from exc


def upload(
    folder: str | Path,
    repo_id: str,
    repo_type: str = "dataset",
    revision: str | None = None,
    tag: str | None = None,
    api: Any = None,
    message: str = "Upload with PlannerFlows",
) -> str:
    """Upload ``folder`` to the hub (creating the repo / branch if needed), optionally tag it.

    Returns the commit reference the hub reports (or the api's return value as a string).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise PFError(f"not a directory: {folder}")
    check_repo_id(repo_id)
    check_revision(revision)
    check_revision(tag)
    if api is None:
        from huggingface_hub import HfApi

        api = HfApi()
    try:
        api.create_repo(repo_id, repo_type=repo_type, exist_ok=True)
        if revision and revision != "main":
            api.create_branch(repo_id, branch=revision, repo_type=repo_type, exist_ok=True)
        info = api.upload_folder(
            folder_path=str(folder),
            repo_id=repo_id,
            repo_type=repo_type,
            revision=revision,
            commit_message=message,
            ignore_patterns=[".tmp-*", "**/.tmp-*", ".cache/**", "checkpoints/**"],
        )
        if tag:
            api.create_tag(repo_id, tag=tag, revision=revision, repo_type=repo_type, exist_ok=True)
    except PFError:
        raise
    except Exception as exc:
        raise PFError(f"upload of {folder} to {repo_id} failed: {_first_line(exc)}") from exc
    return str(getattr(info, "oid", None) or getattr(info, "commit_url", None) or info)
