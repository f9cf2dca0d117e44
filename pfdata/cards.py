"""Dataset cards: ``datasets_cards/<scenario>.md`` templates filled with a dataset's facts.

Placeholders are ``{{name}}``; the Hugging Face YAML header's ``configs`` block points
``datasets.load_dataset`` at the Parquet files of each split.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from pfdata.errors import PFError

TEMPLATES = Path(__file__).resolve().parents[1] / "datasets_cards"

_FALLBACK = """---
license: bsd-3-clause
task_categories:
- robotics
size_categories:
- {{size_category}}
tags:
- motion-planning
- plannerflows
- {{scenario}}
{{configs}}
---

# PlannerFlows expert demonstrations ({{scenario}})

{{summary}}
"""


def size_category(n: int) -> str:
    """Hugging Face ``size_categories`` label for ``n`` rows."""
    for limit, label in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"), (1_000_000, "100K<n<1M")):
        if n < limit:
            return label
    return "1M<n<10M" if n < 10_000_000 else "10M<n<100M"


def configs_yaml(info: dict[str, Any]) -> str:
    """The ``configs:`` block: one default config with a data file glob per non-empty split."""
    lines = ["configs:", "- config_name: default", "  data_files:"]
    for split, files in info.get("data_files", {}).items():
        if files:
            lines += [f"  - split: {split}", f"    path: data/{split}/*.parquet"]
    lines += ["- config_name: problems", "  data_files: meta/problems.parquet"]
    lines += ["- config_name: scenes", "  data_files: meta/scenes.parquet"]
    return "\n".join(lines)


def summary(info: dict[str, Any]) -> str:
    c = info["counts"]
    rows = "\n".join(
        f"| {s} | {c[s]['scenes']} | {c[s]['problems']} | {c[s]['configs']} |" for s in ("train", "val", "test")
    )
    return (
        "| split | scenes | paths | configurations |\n|---|---|---|---|\n" + rows + "\n\n"
        f"Expert: `{json.dumps(info['generator']['expert'], sort_keys=True)}`; seed {info['generator']['seed']}; "
        f"{info.get('replaced_pairs', 0)} unsolved pairs replaced. Format `{info['codebase_version']}`."
    )


def render_card(info: dict[str, Any], template: str | None = None) -> str:
    """The card text of a dataset (``info`` as in ``meta/info.json``)."""
    if template is None:
        f = TEMPLATES / f"{info['scenario_name']}.md"
        template = f.read_text() if f.is_file() else _FALLBACK
    g = info["generator"]
    values = {
        "scenario": info["scenario_name"],
        "dof": str(info["dof"]),
        "size_category": size_category(int(info["num_configs"])),
        "configs": configs_yaml(info),
        "summary": summary(info),
        "num_scenes": str(info["num_scenes"]),
        "num_problems": str(info["num_problems"]),
        "num_configs": str(info["num_configs"]),
        "pairs": str(g["pairs"]),
        "seed": str(g["seed"]),
        "planner": str(g["expert"]["planner"]),
        "iterations": str(g["expert"]["iterations"]),
        "spacing": str(g["expert"]["spacing"]),
        "version": info["codebase_version"],
    }
    out = re.sub(r"\{\{(\w+)\}\}", lambda m: values.get(m.group(1), m.group(0)), template)
    left = re.findall(r"\{\{(\w+)\}\}", out)
    if left:
        raise PFError(f"dataset card template has unknown placeholder {{{{{left[0]}}}}}")
    return out


def write_card(root: str | Path, info: dict[str, Any]) -> Path:
    """Write ``root/README.md`` atomically."""
    import os

    from pfdata.cliutil import atomic_path

    path = Path(root) / "README.md"
    with atomic_path(path) as tmp:
        tmp.write_text(render_card(info))
        os.chmod(tmp, 0o644)
    return path
