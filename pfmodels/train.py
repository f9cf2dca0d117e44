"""The one training loop of every architecture (MAP loss, validation, checkpoints, resume).

Loss per batch: mean negative log-likelihood + the Gaussian weight prior ‖θ‖²/(2σ²N)
(:meth:`~pfmodels.base.PlannerModel.prior_penalty`; N = training rows), Adam, gradient
clipping. Every epoch: validation NLL on the val split (unseen scenes), ``metrics.jsonl``,
the best model so far in ``out`` (``config.json`` + ``model.safetensors`` + card) and a
resumable checkpoint in ``out/checkpoints/``. Shuffling and condition masking draw from a
generator seeded by (seed, epoch), so a resumed run ends with the same weights as an
uninterrupted one.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from pfdata.cliutil import write_text_atomic
from pfdata.errors import PFError
from pfmodels.base import Batch
from pfmodels.checkpoint import load_checkpoint, read_checkpoint_state, save_checkpoint
from pfmodels.data import TrainingData
from pfmodels.io import save_model
from pfmodels.registry import build, make_config

#: Settings that must match for a run to resume from a checkpoint.
_RESUME_KEYS = ("arch", "hparams", "seed", "batch_size", "scenes_per_batch", "lr", "fingerprint")


def _subset(rows: Batch, limit: int, seed: int = 12345) -> Batch:
    n = next(iter(rows.values())).shape[0]
    if n <= limit:
        return rows
    idx = torch.randperm(n, generator=torch.Generator().manual_seed(seed))[:limit].sort().values
    return {k: v[idx] for k, v in rows.items()}


def scene_grouped_batches(
    scenes: torch.Tensor, batch_size: int, scenes_per_batch: int, generator: torch.Generator
) -> list[torch.Tensor]:
    """One epoch's batches (row indices): every row once, each batch from ``scenes_per_batch`` scenes.

    The obstacle encoder runs once per distinct scene of a batch and dominates a step's cost
    (512 points each), so batches mix a few random scenes instead of all of them: scenes are
    shuffled into groups, each group's rows shuffled and cut into batches, and the batches of
    all groups shuffled.
    """
    uniq = torch.unique(scenes)
    order = uniq[torch.randperm(len(uniq), generator=generator)]
    batches: list[torch.Tensor] = []
    for i in range(0, len(order), max(1, scenes_per_batch)):
        rows = torch.nonzero(torch.isin(scenes, order[i : i + scenes_per_batch])).squeeze(1)
        rows = rows[torch.randperm(len(rows), generator=generator)]
        batches.extend(rows.split(batch_size))
    return [batches[j] for j in torch.randperm(len(batches), generator=generator).tolist()]


def mean_nll(model: Any, rows: Batch, clouds: torch.Tensor, condition: str = "all", batch_size: int = 4096) -> float:
    """Mean NLL (nats per dimension) of ``rows`` under ``model``."""
    n = next(iter(rows.values())).shape[0]
    total = 0.0
    model.eval()
    with torch.inference_mode():
        for i in range(0, n, batch_size):
            batch = {k: v[i : i + batch_size] for k, v in rows.items()}
            total += float(model.nll(batch, clouds, condition).double().sum())
    return total / max(n, 1) / int(model.config["dof"])


def _metrics_lines(path: Path, upto_epoch: int) -> list[str]:
    if not path.is_file():
        return []
    keep = []
    for line in path.read_text().splitlines():
        try:
            if int(json.loads(line)["epoch"]) <= upto_epoch:
                keep.append(line)
        except (ValueError, KeyError, TypeError):
            continue
    return keep


def train(
    data: TrainingData,
    out: str | Path,
    arch: str = "flow",
    hparams: dict[str, Any] | None = None,
    epochs: int = 20,
    batch_size: int = 512,
    lr: float = 1e-3,
    seed: int = 0,
    scenes_per_batch: int = 8,
    progress: bool = True,
    command: str | None = None,
    val_max: int = 20_000,
    on_epoch_end: Callable[[int, dict[str, Any]], None] | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train ``arch`` on ``data`` into the model folder ``out`` (resuming if it holds a checkpoint).

    Returns the summary ``{"best_val_nll", "best_epoch", "epochs", "out"}``.
    """
    if epochs < 1 or batch_size < 1 or not lr > 0:
        raise PFError(f"need epochs >= 1, batch size >= 1 and lr > 0 (got {epochs}, {batch_size}, {lr})")
    out = Path(out)
    ckpt_dir = out / "checkpoints"
    torch.manual_seed(seed)
    config = make_config(arch, data.meta, hparams)
    model = build(config)
    train_rows = model.prepare_split(data.split("train"))
    val_rows = _subset(model.prepare_split(data.split("val")), val_max)
    n_train = next(iter(train_rows.values())).shape[0]
    n_val = next(iter(val_rows.values())).shape[0]
    config["training"] = {
        "epochs": epochs,
        "batch_size": batch_size,
        "scenes_per_batch": scenes_per_batch,
        "lr": lr,
        "seed": seed,
        "command": command,
    }
    config["data"] = {
        "source": data.source,
        "fingerprint": data.fingerprint,
        "train_rows": n_train,
        "val_rows": n_val,
        "generator": (dict(data.dataset.info).get("generator") if data.dataset is not None else None),
    }
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    resume = {
        "arch": arch,
        "hparams": config["hparams"],
        "seed": seed,
        "batch_size": batch_size,
        "lr": lr,
        "scenes_per_batch": scenes_per_batch,
        "fingerprint": data.fingerprint,
    }
    start_epoch, best, best_epoch = 0, math.inf, 0
    state = read_checkpoint_state(ckpt_dir)
    if state is not None:
        old = state.get("resume", {})
        diff = [k for k in _RESUME_KEYS if old.get(k) != resume[k]]
        if diff:
            raise PFError(
                f"{out} holds a checkpoint of a different training ({', '.join(diff)} differ): use another --out"
            )
        state = load_checkpoint(ckpt_dir, model, optimizer)
        start_epoch, best, best_epoch = int(state["epoch"]), float(state["best_val"]), int(state["best_epoch"])
        if start_epoch >= epochs:
            log(f"{out}: already trained for {start_epoch} epochs (best val NLL {best:.4f} at epoch {best_epoch})")
        else:
            log(f"resuming {out} after epoch {start_epoch}")
    metrics_path = out / "metrics.jsonl"
    lines = _metrics_lines(metrics_path, start_epoch)
    params = [p for p in model.parameters() if p.requires_grad]
    dof = int(config["dof"])
    for epoch in range(start_epoch, epochs):
        t0 = time.perf_counter()
        gen = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
        order = scene_grouped_batches(train_rows["scene"], batch_size, scenes_per_batch, gen)
        model.train()
        tot, count, skipped = 0.0, 0, 0
        bar = tqdm(order, desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
        for idx in bar:
            batch = {k: v[idx] for k, v in train_rows.items()}
            nll = model.loss(batch, data.clouds, gen).mean()
            loss = nll + model.prior_penalty(n_train)
            if not torch.isfinite(loss):
                skipped += 1
                continue
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            optimizer.step()
            tot += float(nll.detach()) * idx.numel()
            count += idx.numel()
            bar.set_postfix(nll=f"{float(nll.detach()) / dof:.3f}")
        if count == 0:
            raise PFError(f"training diverged in epoch {epoch + 1} (every loss non-finite): lower --lr")
        val = mean_nll(model, val_rows, data.clouds)
        record = {
            "epoch": epoch + 1,
            "train_nll": tot / count / dof,
            "val_nll": val,
            "skipped_batches": skipped,
            "time_s": round(time.perf_counter() - t0, 3),
        }
        if val < best:
            best, best_epoch = val, epoch + 1
            model.config["metrics"] = {"val_nll_per_dim": val, "best_epoch": best_epoch}
            save_model(model, out)
        record["best_val_nll"] = best
        lines.append(json.dumps(record))
        write_text_atomic(metrics_path, "\n".join(lines) + "\n")
        save_checkpoint(
            ckpt_dir,
            model,
            optimizer,
            {"epoch": epoch + 1, "best_val": best, "best_epoch": best_epoch, "resume": resume},
        )
        log(
            f"epoch {epoch + 1}/{epochs}: train NLL {record['train_nll']:.4f}, val NLL {val:.4f} nats/dim "
            f"(best {best:.4f} @ {best_epoch}), {record['time_s']:.1f} s"
        )
        if on_epoch_end is not None:
            on_epoch_end(epoch + 1, record)
    return {"best_val_nll": best, "best_epoch": best_epoch, "epochs": epochs, "out": str(out)}
