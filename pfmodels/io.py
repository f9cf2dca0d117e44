"""Saving and loading models (PyTorchModelHubMixin-style folders), and pushing them.

A model folder holds ``config.json`` (``format_version``, ``arch``, ``scenario``, ``dof``,
bounds, hyper-parameters, training and data provenance, metrics), ``model.safetensors`` and a
model card ``README.md``. Loading never unpickles; only these fixed file names are read.
Sources: a directory, a hub repo id (``org/name[@revision]``, via :func:`pfdata.hub.download`),
or ``pretrained:2d|4d|6d`` (shipped in ``pfmodels/pretrained/<scenario>/``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from pfdata.cliutil import atomic_path, write_text_atomic
from pfdata.errors import PFError
from pfmodels.registry import FORMAT_VERSION, build

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
CARD_NAME = "README.md"
PRETRAINED_DIR = Path(__file__).parent / "pretrained"
#: Shipped models: ``<scenario>`` is the flow, ``<scenario>-<arch>`` a baseline (``2d-cvae``, ``2d-mpnet``).
PRETRAINED = tuple(f"{s}{a}" for s in ("2d", "4d", "6d") for a in ("", "-cvae", "-mpnet"))


# ------------------------------------------------------------------ saving
def save_model(model: Any, directory: str | Path, card: dict[str, Any] | None = None) -> Path:
    """Write ``config.json``, ``model.safetensors`` and ``README.md`` atomically into ``directory``.

    ``card`` entries (e.g. eval metrics) are merged into ``config["card"]`` before writing.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if card:
        model.config.setdefault("card", {}).update(card)
    tensors = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    with atomic_path(directory / WEIGHTS_NAME) as tmp:
        save_file(tensors, str(tmp), metadata={"format": "pt", "arch": str(model.config["arch"])})
    write_text_atomic(directory / CONFIG_NAME, json.dumps(model.config, indent=1) + "\n")
    write_text_atomic(directory / CARD_NAME, render_card(model.config))
    return directory


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _dataset_lines(config: dict[str, Any]) -> list[str]:
    """The card's line saying how the training dataset was generated (when the config knows)."""
    gen = config.get("data", {}).get("generator")
    if not isinstance(gen, dict) or not {"scenario", "maps", "pairs", "seed"} <= set(gen):
        return []
    ex = gen.get("expert") or {}
    expert = f"; expert {ex.get('planner')} ({ex.get('iterations')} iterations/samples)" if ex else ""
    cmd = (
        f"pfdata generate --scenario {gen['scenario']} --maps {gen['maps']} --pairs {gen['pairs']} --seed {gen['seed']}"
    )
    return [f"- dataset: `{cmd}`{expert}"]


def render_card(config: dict[str, Any]) -> str:
    """The model card (Markdown with YAML front matter) of a config."""
    tr = config.get("training", {})
    data = config.get("data", {})
    # architectures may describe themselves (class attributes card_kind, card_summary, card_usage)
    from pfmodels.registry import get_arch

    cls = get_arch(config["arch"])
    summary = getattr(cls, "card_summary", None)
    summary_lines = (
        [summary]
        if summary
        else [
            "A conditional distribution Q(q | ω, q_init, q_target) over configurations, trained on",
            "expert (near-optimal) paths, used as the sampling distribution of RRT*-family planners",
            "(Lai et al., *Learning to Plan Optimally with Flow-based Motion Planner*, CoRL 2020).",
        ]
    )
    usage = list(
        getattr(cls, "card_usage", None)
        or [
            "import pfmodels",
            'model = pfmodels.load("<this repo or folder>")',
            's = model.sampler(scenario, start, goal, condition="all", seed=0)',
            "Q = s.draw(1000)",
        ]
    )
    kind = getattr(cls, "card_kind", "sampler")
    lines = [
        "---",
        "library_name: plannerflows",
        "tags: [motion-planning, normalizing-flows, plannerflows]",
        "license: bsd-3-clause",
        "---",
        f"# PlannerFlows {config['arch']} {kind} for scenario `{config['scenario']}` ({config['dof']} dof)",
        "",
        *summary_lines,
        "",
        "```python",
        *usage,
        "```",
        "",
        "## Training",
        f"- command: `{tr.get('command') or 'pfmodels train (Python API)'}`",
        f"- data: `{data.get('source', '?')}`, fingerprint `{data.get('fingerprint', '?')}`, "
        f"{data.get('train_rows', '?')} train / {data.get('val_rows', '?')} val configurations",
        *_dataset_lines(config),
        f"- epochs {tr.get('epochs', '?')}, batch size {tr.get('batch_size', '?')}, lr {tr.get('lr', '?')}, "
        f"seed {tr.get('seed', '?')}",
        "",
        "## Hyper-parameters",
        "| name | value |",
        "|---|---|",
    ]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in config.get("hparams", {}).items()]
    metrics = dict(config.get("metrics", {}))
    metrics.update(config.get("card", {}).get("eval", {}))
    if metrics:
        lines += ["", "## Metrics", "| metric | value |", "|---|---|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in metrics.items() if not isinstance(v, (dict, list))]
    lines += ["", f"Format version {config.get('format_version')}; files: config.json, model.safetensors.", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------- loading
def read_config(directory: Path) -> dict[str, Any]:
    """``config.json`` of a model folder, checked for format version and required keys."""
    path = directory / CONFIG_NAME
    if not path.is_file():
        raise PFError(f"not a model folder (no {CONFIG_NAME}): {directory}")
    try:
        config = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PFError(f"corrupt {path}: {exc}") from exc
    if not isinstance(config, dict):
        raise PFError(f"corrupt {path}: not a JSON object")
    version = config.get("format_version")
    if not isinstance(version, int):
        raise PFError(f"{path}: missing or invalid format_version")
    if version > FORMAT_VERSION:
        raise PFError(
            f"{path} has format_version {version}, newer than this pfmodels supports ({FORMAT_VERSION}): upgrade"
        )
    for key in ("arch", "scenario", "dof", "bounds", "continuous", "workspace_dim", "hparams"):
        if key not in config:
            raise PFError(f"{path}: missing key {key!r}")
    return config


def load_dir(directory: str | Path) -> Any:
    """The model saved in ``directory``."""
    directory = Path(directory)
    config = read_config(directory)
    model = build(config)
    weights = directory / WEIGHTS_NAME
    if not weights.is_file():
        raise PFError(f"model folder {directory} has no {WEIGHTS_NAME}")
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise PFError(f"corrupt {weights}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from exc
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise PFError(f"{weights} does not match its config: missing {missing[:3]}, unexpected {extra[:3]}")
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise PFError(f"{weights}: tensor {k} has shape {tuple(state[k].shape)}, config expects {tuple(v.shape)}")
    model.load_state_dict(state, strict=True)
    model.eval()
    return model


def model_digest(model: Any) -> str:
    """A short content digest of a model: sha256 of its architecture, space and weights (16 hex).

    Two models with the same digest sample identically; benchmarks record it per run so that a
    resumed run notices when a model name (e.g. ``pretrained:2d``) now means other weights.
    """
    import hashlib

    h = hashlib.sha256()
    keep = {k: model.config[k] for k in ("arch", "dof", "bounds", "continuous", "hparams") if k in model.config}
    h.update(json.dumps(keep, sort_keys=True).encode())
    for name, t in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def resolve(source: str | Path, revision: str | None = None) -> Path:
    """The local folder of a model source (directory, ``pretrained:X``, or hub repo id)."""
    text = str(source)
    if text.startswith("pretrained:"):
        name = text.split(":", 1)[1]
        if name not in PRETRAINED:
            raise PFError(f"unknown pretrained model {name!r}: choose one of {', '.join(PRETRAINED)}")
        path = PRETRAINED_DIR / name
        if not (path / CONFIG_NAME).is_file():
            raise PFError(f"no pretrained model {name} is shipped in this installation")
        return path
    path = Path(text).expanduser()
    if path.is_dir():
        return path
    if path.exists():
        raise PFError(f"a model is a folder (config.json + model.safetensors), not a file: {path}")
    if text.startswith((".", "/", "~")) or text.count("/") > 1 or "\\" in text:
        raise PFError(f"model folder not found: {path}")
    from pfdata import hub

    repo_id, rev = hub.parse_source(text)
    return hub.download(
        repo_id, repo_type="model", revision=revision or rev, allow_patterns=[CONFIG_NAME, WEIGHTS_NAME, CARD_NAME]
    )


def load_model(source: str | Path, revision: str | None = None) -> Any:
    """Load a model from a directory, ``pretrained:2d|4d|6d`` or a hub repo id."""
    return load_dir(resolve(source, revision))


def push_model(
    directory: str | Path,
    repo_id: str,
    revision: str | None = None,
    api: Any = None,
    tag: str | None = None,
) -> str:
    """Check that ``directory`` loads, then upload it as a model repo (:func:`pfdata.hub.upload`)."""
    from pfdata import hub

    directory = Path(directory)
    hub.check_repo_id(repo_id)
    model = load_dir(directory)
    msg = f"PlannerFlows {model.config['arch']} model for {model.config['scenario']}"
    return hub.upload(directory, repo_id, repo_type="model", revision=revision, tag=tag, api=api, message=msg)
