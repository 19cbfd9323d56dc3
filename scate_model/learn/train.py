"""``train(config, data, *, generator) -> Checkpoint``: ScaTE and its baselines.

Loss (paper eq. 8), over the points of a batch of crops::

    L = mean over labelled (positive point, wheel) pairs of REG        (Gaussian NLL, eq. 3)
      + CLS(method)

    scate      mean over positives of ||g(x) - C_p||^2 + mean over unlabeled of CE (eqs. 4-7)
    svdd       mean over positives of ||g(x) - C_p||^2                 (one-class Deep SVDD)
    soft_svdd  R^2 + mean over positives of max(0, d^2 - R^2) / nu     (soft-boundary SVDD)
    nnpu       pi R_p^+ + max(0, R_u^- - pi R_p^-)                      (non-negative PU risk)

The positive centre C_p is fixed at the normalised mean embedding of the first batch's positives
(as Deep SVDD fixes it; :func:`initial_centre`). soft_svdd's R^2 is 0 during a warm-up, then the
(1 - nu) quantile of the positives' d^2, refreshed every 50 steps and once more after the last
step (Ruff et al.'s line search; :func:`final_radius_quantile`).

Everything random comes from ``generator`` (model init, crops, augmentation, dropout, the random
sub-sampling): the same generator state gives the same checkpoint, bitwise, on the same machine.
With ``out_dir``, a resumable checkpoint ``last.pt`` is written every ``checkpoint_every`` steps
with the optimiser and RNG states, ``losses.csv`` with every step's losses, and at the end
``model.pt`` (weights and metadata only, with the training positives' score quantiles of
:mod:`scate_model.learn.calibrate`, and R^2 rescaled there with ``score_midpoint = "otsu"``) and
``losses.png``; rerunning with the same arguments continues from ``last.pt``.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from scate_gym.io import atomic_write_bytes
from scate_gym.progress import progress_bar
from scate_gym.provenance import run_header
from scate_model.learn.calibrate import otsu_radius2, score_quantile_meta
from scate_model.learn.checkpoint import (
    Checkpoint,
    CheckpointError,
    load_checkpoint,
    manifest_hash,
    save_checkpoint,
)
from scate_model.learn.config import TrainConfig
from scate_model.learn.data import Crop, TrainingData
from scate_model.learn.losses import (
    gaussian_nll,
    nnpu_risk,
    prototype_cross_entropy,
    sinkhorn,
    soft_svdd_loss,
    squared_distance,
)
from scate_model.learn.model import ScaTENet
from scate_model.learn.neighbours import collate, levels_for
from scate_model.learn.randlanet import Levels

__all__ = [
    "LOSS_COLUMNS",
    "Batch",
    "build_model",
    "compute_losses",
    "make_batch",
    "train",
    "training_batch",
]

LOSS_COLUMNS = ("step", "total", "reg", "cls", "svdd", "ce", "lr")


@dataclass
class Batch:
    """Collated crops: ``levels`` plus ``positive`` (B, N) bool, ``target`` (B, N, W),
    ``state`` (B, N, W, S)."""

    levels: Any
    positive: torch.Tensor
    target: torch.Tensor
    state: torch.Tensor
    cluster_label: torch.Tensor | None = None
    """(B, N) int64 stored ScaTE cluster label per point, -1 where none is current."""
    second_view: Any = None
    """Levels of a second augmentation of the same points (ScaTE with ``views = 2``)."""

    def to(self, device: torch.device | str) -> Batch:
        return Batch(
            self.levels.to(device),
            self.positive.to(device),
            self.target.to(device),
            self.state.to(device),
            None if self.cluster_label is None else self.cluster_label.to(device),
            None if self.second_view is None else self.second_view.to(device),
        )


def make_batch(crops: list[Crop], cluster_label: list[np.ndarray] | None = None) -> Batch:
    return Batch(
        levels=collate([c.levels for c in crops]),
        positive=torch.from_numpy(np.stack([c.positive for c in crops])),
        target=torch.from_numpy(np.stack([c.target for c in crops])),
        state=torch.from_numpy(np.stack([c.state for c in crops])),
        cluster_label=None
        if cluster_label is None
        else torch.from_numpy(np.stack(cluster_label).astype(np.int64)),
    )


class ClusterLabels:
    """ScaTE's stored cluster labels per tile point, and the step each was computed at."""

    def __init__(self, data: TrainingData, relabel_every: int) -> None:
        self.relabel_every = relabel_every
        self.labels = [np.full(len(t.points), -1, np.int16) for t in data.tiles]
        self.stamps = [np.full(len(t.points), -(2**30), np.int32) for t in data.tiles]

    def current(self, crop: Crop, step: int) -> np.ndarray:
        """(N,) labels of the crop's points, -1 where missing or older than ``relabel_every``."""
        lab = self.labels[crop.tile][crop.index].astype(np.int64)
        stale = step - self.stamps[crop.tile][crop.index] >= self.relabel_every
        lab[stale] = -1
        return lab

    def store(self, crops: list[Crop], positive: np.ndarray, labels_u: np.ndarray, step: int):
        """Write back the labels used for the unlabeled points (``labels_u`` in batch order);
        points whose label was recomputed this step get this step's stamp."""
        start = 0
        for b, crop in enumerate(crops):
            idx = crop.index[~positive[b]]
            new = labels_u[start : start + len(idx)]
            start += len(idx)
            changed = self.labels[crop.tile][idx] != new
            stale = step - self.stamps[crop.tile][idx] >= self.relabel_every
            refresh = stale | changed
            self.labels[crop.tile][idx] = new
            self.stamps[crop.tile][idx[refresh]] = step

    def state(self) -> dict[str, list[torch.Tensor]]:
        return {
            "labels": [torch.from_numpy(a.copy()) for a in self.labels],
            "stamps": [torch.from_numpy(a.copy()) for a in self.stamps],
        }

    def load(self, state: dict[str, list[torch.Tensor]]) -> None:
        self.labels = [t.numpy().copy() for t in state["labels"]]
        self.stamps = [t.numpy().copy() for t in state["stamps"]]


def second_view(crops: list[Crop], config: TrainConfig, rng: np.random.Generator) -> Levels:
    """Another random rotation about z, scale and sub-sampling of each crop's points, same
    point order (row i of both views is the same map point)."""
    views = []
    for crop in crops:
        angle = float(rng.uniform(-np.pi, np.pi))
        scale = float(rng.uniform(*config.scale_range))
        c, s = np.cos(angle), np.sin(angle)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pts = (crop.levels.xyz[0].astype(np.float64) @ rot.T * scale).astype(np.float32)
        views.append(levels_for(pts, config.model, rng=rng))
    return collate(views)


def training_batch(
    crops: list[Crop],
    config: TrainConfig,
    rng: np.random.Generator,
    stored: list[np.ndarray] | None = None,
) -> Batch:
    """The batch one training step sees: ``crops`` (with their stored cluster labels, if any)
    and, for ScaTE with ``views = 2``, a second augmentation of the same points drawn from
    ``rng``."""
    batch = make_batch(crops, stored)
    if config.method == "scate" and config.model.views == 2:
        batch.second_view = second_view(crops, config, rng)
    return batch


def draw_crops(data: TrainingData, config: TrainConfig, rng: np.random.Generator) -> list[Crop]:
    """``batch_size`` crops; redrawn (up to 20 times) until the batch holds a positive."""
    for _ in range(20):
        crops = [
            data.crop(
                rng,
                crop_points=config.crop_points,
                model=config.model,
                rotate=config.rotate,
                scale_range=config.scale_range,
                centre_jitter_m=config.centre_jitter_m,
            )
            for _ in range(config.batch_size)
        ]
        if any(c.positive.any() for c in crops):
            return crops
    raise ValueError("20 batches in a row without a positive point: lower centre_jitter_m")


def build_model(config: TrainConfig, num_wheels: int, seed: int) -> ScaTENet:
    """A freshly initialised network; weights drawn from ``seed`` without touching torch's
    global RNG state (it is forked and restored)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = ScaTENet(config.model, num_wheels, config.method)
    if config.method == "soft_svdd":
        net.radius2.fill_(0.0)
    return net


def compute_losses(
    net: ScaTENet,
    config: TrainConfig,
    batch: Batch,
    step: int,
    generator: torch.Generator | None = None,
) -> dict[str, torch.Tensor]:
    """Losses of one batch (see the module docstring); ``total`` is back-propagated."""
    x = net.features(batch.levels)
    pos = batch.positive
    zero = x.new_zeros(())
    # regression: each wheel only where it has a label
    nll_sum, count = zero, 0
    for w in range(net.num_wheels):
        mask = torch.isfinite(batch.target[..., w])
        if mask.any():
            mean, std = net.regress(x[mask], batch.state[..., w, :][mask], w)
            nll_sum = nll_sum + gaussian_nll(mean, std, batch.target[..., w][mask]).sum()
            count += int(mask.sum())
    reg = nll_sum / max(count, 1)
    svdd, ce = zero, zero
    extra: dict[str, torch.Tensor] = {}
    if not pos.any():
        raise ValueError("a training batch without positive points")
    if config.method == "nnpu":
        logits = net.embed(x)
        cls, risk = nnpu_risk(
            logits[pos], logits[~pos], config.class_prior, config.nnpu_beta, config.nnpu_gamma
        )
        # what is logged as ``cls`` (and ranks ``--restarts``) is the non-negative risk
        # estimate; the loss back-propagated is ``cls``, which on a gradient-ascent step is
        # ``-gamma`` times the negative part (about 0 near a collapse), not a risk
        logged_cls = risk
    else:
        z = net.embed(x)
        zp = z[pos]
        warm = config.method != "soft_svdd" and step < config.svdd_warmup_steps
        if not bool(net.centre_set) and not warm:
            with torch.no_grad():
                net.centre.copy_(initial_centre(zp, net.euclidean))
                net.centre_set.fill_(True)
        d2 = squared_distance(zp, net.centre)
        if warm:
            svdd = zero  # no SVDD term and no C_p yet (svdd_warmup_steps)
        elif config.method == "soft_svdd":
            if step >= config.radius_warmup_steps and step % 50 == 0:
                with torch.no_grad():
                    net.radius2.copy_(torch.quantile(d2.detach(), 1.0 - config.nu))
            svdd = soft_svdd_loss(d2, net.radius2, config.nu)
        else:
            svdd = d2.mean()
        cls = svdd
        if config.method == "scate":
            m = net.config
            feats = z[~pos] if m.cluster_features == "embedding" else F.normalize(x[~pos], dim=-1)
            scores = feats @ net.cluster_prototypes().T
            marginals = None
            if net.uses_centre_prototype:
                rest = (1.0 - m.centre_share) / (m.num_prototypes - 1)
                marginals = torch.full((m.num_prototypes,), rest, device=scores.device)
                marginals[0] = m.centre_share
            code_t = m.code_temperature or m.temperature
            if batch.second_view is not None:
                # swapped prediction: each view's posterior against the other view's codes
                z2 = net.embed(net.features(batch.second_view))[~pos]
                protos = net.cluster_prototypes()
                scores2 = z2 @ protos.T
                codes1 = sinkhorn(scores, code_t, m.sinkhorn_iters, marginals=marginals)
                codes2 = sinkhorn(scores2, code_t, m.sinkhorn_iters, marginals=marginals)
                if m.assignment == "hard":
                    codes1 = F.one_hot(codes1.argmax(dim=1), m.num_prototypes).to(scores)
                    codes2 = F.one_hot(codes2.argmax(dim=1), m.num_prototypes).to(scores)
                ce = 0.5 * (
                    prototype_cross_entropy(scores, codes2, m.temperature)
                    + prototype_cross_entropy(scores2, codes1, m.temperature)
                )
                total = config.regression_weight * reg + svdd + ce
                return {
                    "total": total,
                    "reg": reg.detach(),
                    "cls": (svdd + ce).detach(),
                    "svdd": svdd,
                    "ce": ce,
                }
            assignment = sinkhorn(scores, code_t, m.sinkhorn_iters, marginals=marginals)
            if batch.cluster_label is not None:
                # self-labelling: keep each point's stored label while it is current; a new
                # label is drawn from the point's Sinkhorn row, so the prototype shares hold
                # even while the embeddings are still alike (argmax would give them all the
                # same label, and the stored labels would lock that collapse in)
                stored = batch.cluster_label[~pos]
                drawn = torch.multinomial(assignment, 1, generator=generator).squeeze(1)
                labels_u = torch.where(stored >= 0, stored, drawn)
                assignment = F.one_hot(labels_u, m.num_prototypes).to(scores)
                extra["labels_u"] = labels_u
            elif m.assignment == "hard":
                assignment = F.one_hot(assignment.argmax(dim=1), m.num_prototypes).to(scores)
            elif m.assignment == "sampled":
                # one-hot codes drawn from the Sinkhorn rows: the prototype shares hold in
                # expectation even where rows are alike (argmax would put them all in one)
                pick = torch.multinomial(assignment, 1, generator=generator).squeeze(1)
                assignment = F.one_hot(pick, m.num_prototypes).to(scores)
            ce = prototype_cross_entropy(scores, assignment, m.temperature)
            cls = svdd + ce
    total = config.regression_weight * reg + cls
    if config.method != "nnpu":
        logged_cls = cls
    return {
        "total": total,
        "reg": reg.detach(),
        "cls": logged_cls.detach(),
        "svdd": svdd,
        "ce": ce,
        **extra,
    }


def initial_centre(zp: torch.Tensor, euclidean: bool, eps: float = 0.1) -> torch.Tensor:
    """C_p (D,) from the positives' embeddings ``zp`` (n, D): their mean, unit-normalised on
    the unit sphere; with ``euclidean`` the mean with every component smaller than ``eps`` in
    size pushed out to ``+-eps`` (Ruff et al.'s rule: a centre near zero is easy to reach
    with the weights alone)."""
    c = zp.mean(dim=0)
    if not euclidean:
        return F.normalize(c, dim=0)
    sign = torch.where(c < 0, -1.0, 1.0).to(c)
    return torch.where(c.abs() < eps, sign * eps, c)


def final_radius_quantile(config: TrainConfig) -> float | None:
    """The quantile of the positives' d^2 that R^2 is set to after training, or None (R^2
    stays): ``radius_quantile`` for scate and svdd (when > 0); 1 - nu for soft_svdd, Ruff et
    al.'s line search for R run once more on the final network (during training R^2 is
    refreshed only every 50 steps, from one batch, and the distances move in between)."""
    if config.method == "soft_svdd":
        return 1.0 - config.nu
    if config.method in ("scate", "svdd") and config.model.radius_quantile > 0:
        return config.model.radius_quantile
    return None


@torch.no_grad()
def calibrate_radius(
    net: ScaTENet,
    config: TrainConfig,
    data: TrainingData,
    rng: np.random.Generator,
    device: str,
    batches: int = 8,
    quantile: float | None = None,
) -> float:
    """Set R^2 to the ``quantile`` (default ``radius_quantile``) of the positives' d^2 over
    ``batches`` fresh batches, in eval mode (no dropout); returns R^2. Uses only positive
    labels."""
    q = config.model.radius_quantile if quantile is None else quantile
    net.eval()
    d2 = []
    for _ in range(batches):
        batch = make_batch(draw_crops(data, config, rng)).to(device)
        z = net.embed(net.features(batch.levels))[batch.positive]
        d2.append(squared_distance(z, net.centre))
    r2 = torch.quantile(torch.cat(d2), q).clamp_min(1e-6)
    net.radius2.copy_(r2)
    net.train()
    return float(r2)


def dataset_record(data: TrainingData) -> dict[str, Any]:
    """The checkpoint's record of its training data: the folder, the manifest's hash and,
    where only the first ``terrains`` terrains were used, their seeds."""
    record: dict[str, Any] = {
        "folder": str(data.folder),
        "manifest_sha256": manifest_hash(data.manifest),
    }
    if data.terrains is not None:
        record["terrain_seeds"] = list(data.terrain_seeds)
    return record


def _meta(data: TrainingData, step: int, header: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint's metadata: the run ``header`` (:func:`~scate_gym.provenance.run_header`),
    the dataset it was trained on and the normalisation constants."""
    return {
        **header,
        "vehicle": data.manifest["vehicle"],
        "scene": data.manifest["config"]["scene"],
        "dataset": dataset_record(data),
        "dataset_schema_version": data.manifest["schema_version"],
        "num_wheels": data.num_wheels,
        "static_wheel_load_n": data.static_wheel_load_n,
        "top_speed_mps": data.top_speed_mps,
        "voxel_m": data.voxel_m,
        "step": step,
    }


def _write_csv(path: Path, history: list[list[float]]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(LOSS_COLUMNS)
    for row in history:
        writer.writerow([int(row[0])] + [f"{v:.6g}" for v in row[1:]])
    atomic_write_bytes(path, buf.getvalue().encode())


def plot_losses(history: list[list[float]], path: Path, title: str) -> None:
    """Loss curves (total, regression, classification) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.asarray(history, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(7, 4))
    for col, name in ((1, "total"), (2, "regression NLL"), (3, "classification")):
        y = h[:, col]
        win = max(1, len(y) // 40)
        smooth = np.convolve(y, np.ones(win) / win, mode="valid")
        ax.plot(h[win - 1 :, 0], smooth, label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (moving average)")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def final_objective(losses_csv: str | Path, window: int = 50) -> float:
    """Mean classification objective (``cls`` column: SVDD + clustering CE for scate, the
    non-negative PU risk for nnpu, the method's own loss otherwise) over the
    last ``window`` steps of a run's ``losses.csv``; what ``scate-train --restarts`` minimises.

    Raises:
        ValueError: the file has no ``cls`` column or no rows.
    """
    with open(losses_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "cls" not in rows[0]:
        raise ValueError(f"{losses_csv} has no rows or no 'cls' column")
    tail = [float(r["cls"]) for r in rows[-window:]]
    return sum(tail) / len(tail)


@torch.no_grad()
def _ema_update(ema: dict[str, torch.Tensor], net: torch.nn.Module, decay: float) -> None:
    """``ema = decay * ema + (1 - decay) * weights`` for floating tensors; others copied."""
    for key, value in net.state_dict().items():
        if value.is_floating_point():
            ema[key].mul_(decay).add_(value.detach(), alpha=1.0 - decay)
        else:
            ema[key].copy_(value)


def train(
    config: TrainConfig,
    data: TrainingData,
    *,
    generator: torch.Generator,
    out_dir: str | Path | None = None,
    device: str = "cpu",
    progress: bool = True,
) -> Checkpoint:
    """Train one model; see the module docstring.

    Args:
        config: what to train.
        data: the vehicle's PU training data.
        generator: the only source of randomness.
        out_dir: where ``last.pt``, ``model.pt``, ``losses.csv`` and ``losses.png`` go (and
            where a resumed run finds ``last.pt``); ``None`` keeps everything in memory.
        device: ``"cpu"`` or ``"cuda"``.
        progress: show a progress bar.

    Raises:
        CheckpointError: ``out_dir`` holds a run with another config or dataset.
    """
    header = run_header(packages=("torch", "numpy"))
    out = Path(out_dir) if out_dir is not None else None
    data_hash = manifest_hash(data.manifest)
    seeds = torch.randint(0, 2**62, (2,), generator=generator).tolist()
    net = build_model(config, data.num_wheels, seeds[0])
    rng = np.random.default_rng(seeds[1])
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    history: list[list[float]] = []
    start = 0
    clusters = None
    if config.method == "scate" and config.model.relabel_every > 0:
        clusters = ClusterLabels(data, config.model.relabel_every)
    if out is not None and (out / "last.pt").exists():
        last = load_checkpoint(out / "last.pt")
        if (
            last.config != config
            or last.meta["dataset"]["manifest_sha256"] != data_hash
            or (
                last.meta["dataset"].get("terrain_seeds")
                != dataset_record(data).get("terrain_seeds")
            )
        ):
            raise CheckpointError(
                f"{out / 'last.pt'} belongs to another run (config or dataset differ); choose "
                "another --out or delete that folder"
            )
        assert last.train_state is not None
        net.load_state_dict(last.model)
        optimiser.load_state_dict(last.train_state["optimiser"])
        rng.bit_generator.state = json.loads(last.train_state["numpy_rng"])
        generator.set_state(last.train_state["torch_rng"])
        history = [list(r) for r in last.train_state["history"]]
        if clusters is not None:
            clusters.load(last.train_state["clusters"])
        start = int(last.meta["step"])
    ema: dict[str, torch.Tensor] | None = None
    if config.ema_decay > 0:
        saved = None if start == 0 else last.train_state.get("ema")  # type: ignore[union-attr]
        source = saved if saved is not None else net.state_dict()
        ema = {k: v.detach().clone().to(device) for k, v in source.items()}
    net.to(device)
    net.train()
    dropout_gen = generator if device == "cpu" else None
    net.set_generator(dropout_gen)

    def lr_at(step: int) -> float:
        return config.lr * config.lr_decay ** (step // 50)

    def snapshot(step: int, with_state: bool) -> Checkpoint:
        state = None
        if with_state:
            state = {
                "optimiser": optimiser.state_dict(),
                "numpy_rng": json.dumps(rng.bit_generator.state),
                "torch_rng": generator.get_state(),
                "history": [list(map(float, r)) for r in history],
            }
            if clusters is not None:
                state["clusters"] = clusters.state()
            if ema is not None:
                state["ema"] = {k: v.detach().cpu().clone() for k, v in ema.items()}
        model_state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        return Checkpoint(config, _meta(data, step, header), model_state, state)

    bar = progress_bar(
        config.steps,
        f"{config.method} {data.vehicle_name}",
        "step",
        enabled=progress,
        initial=start,
    )
    try:
        for step in range(start, config.steps):
            for group in optimiser.param_groups:
                group["lr"] = lr_at(step)
            crops = draw_crops(data, config, rng)
            stored = None if clusters is None else [clusters.current(c, step) for c in crops]
            batch = training_batch(crops, config, rng, stored).to(device)
            losses = compute_losses(net, config, batch, step, dropout_gen)
            if clusters is not None and "labels_u" in losses:
                positive = np.stack([c.positive for c in crops])
                clusters.store(crops, positive, losses["labels_u"].cpu().numpy(), step)
            optimiser.zero_grad(set_to_none=True)
            losses["total"].backward()
            if step < config.model.prototype_freeze_steps and net.prototypes_learned:
                net.prototypes.grad = None  # Adam skips a parameter without a gradient
            optimiser.step()
            if ema is not None:
                _ema_update(ema, net, config.ema_decay)
            row = [float(step)] + [
                float(losses[k].detach()) for k in ("total", "reg", "cls", "svdd", "ce")
            ]
            history.append([*row, lr_at(step)])
            bar.update(1)
            bar.set_postfix(loss=f"{row[1]:.3f}")
            done = step + 1
            if out is not None and (done % config.checkpoint_every == 0 or done == config.steps):
                save_checkpoint(out / "last.pt", snapshot(done, with_state=True))
                _write_csv(out / "losses.csv", history)
    finally:
        bar.close()
    net.set_generator(None)
    if ema is not None:
        net.load_state_dict(ema)  # the averaged weights are the model
    quantile = final_radius_quantile(config)
    if quantile is not None:
        calibrate_radius(net, config, data, rng, device, quantile=quantile)
    if config.model.score_midpoint == "otsu":
        # label-free: 0.5 at Otsu's threshold of the whole training tiles' scores
        r2, _ = otsu_radius2(snapshot(config.steps, with_state=False), data)
        net.radius2.fill_(r2)
    final = snapshot(config.steps, with_state=False)
    # label-free operating points for a navigator (scate_model.learn.calibrate); weights unchanged
    final.meta.update(score_quantile_meta(final, data))
    if out is not None:
        save_checkpoint(out / "model.pt", final)
        _write_csv(out / "losses.csv", history)
        plot_losses(history, out / "losses.png", f"{config.method} on {data.vehicle_name}")
    return final
