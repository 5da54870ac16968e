"""The obstacle detector: a small ViT (or the tiny CNN baseline) on twin-rendered frames, one file.

    python -m ground vit-dataset --out runs/vit_dataset       # render train / val / test first
    python -m ground train-vit --model vit                    # the paper's sect. 4.3 detector
    python -m ground train-vit --model cnn                    # the baseline, same data and loop

Loss: binary cross-entropy on the three sector outputs plus ``distance_weight`` x
cross-entropy on the nearest-distance bin. AdamW with a cosine learning-rate schedule and
a linear warm-up. The checkpoint kept (``model.pt``) is the epoch with the best macro F1
over the sectors on the validation split (unseen layouts); the test split (unseen
layouts and unseen colours) is evaluated once, at the end, with that checkpoint.

Augmentation (``augment``): a horizontal mirror (left and right sector labels swapped;
the distance is unchanged), a random permutation of the colour channels and a brightness
scale in [0.8, 1.2]. The channel permutation makes colour a nuisance the network must
ignore, which is what the test split's unseen hues ask for; it never produces the test
hues' exact colours but does move colours across hue bands (documented here since it
bears on how "unseen" the test colours are).

Metrics: ``f1_left``, ``f1_centre``, ``f1_right`` are the F1 of "obstacle" in each
sector, ``sector_macro_f1`` their mean (the issue's "macro F1 per sector", as we read it);
``sector_two_class_macro_f1`` also averages in the F1 of "free" per sector (stricter,
since "obstacle" is the majority class).

Outputs in ``out_dir/run_name/``: ``config.json``, ``epochs.csv``, ``summary.json`` (val
and test metrics: per-sector F1, their macro mean, distance-bin accuracy and macro F1),
``curves.png``, ``confusion.png`` (test split: one 2x2 matrix per sector and the 5x5
distance-bin matrix), ``model.pt``, ``reference_frames.npy`` (for export parity).
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ground.training.skeleton import Best, RunDir, parse_command, progress_bar, pyplot, read_metrics, save_figure, seed_everything
from models.errors import ConfigError


@dataclass
class Config:
    model: str = "vit"
    """'vit' (patch embedding, class token, position embedding, pre-norm encoder blocks, head) or 'cnn' (baseline)"""
    data_dir: str = "runs/vit_dataset"
    """folder with train.npz, val.npz and test.npz from `python -m ground vit-dataset`"""
    seed: int = 1
    """seed of torch and numpy (initialisation, shuffling, augmentation)"""
    epochs: int = 30
    """passes over the training split"""
    batch_size: int = 128
    """minibatch size"""
    learning_rate: float = 2e-3
    """AdamW peak learning rate"""
    weight_decay: float = 0.05
    """AdamW weight decay"""
    warmup_epochs: int = 2
    """epochs of linear learning-rate warm-up before the cosine decay"""
    distance_weight: float = 0.5
    """weight of the distance-bin cross-entropy against the sector BCE"""
    augment: bool = True
    """mirror (left/right labels swapped), colour-channel permutation and brightness jitter"""
    vit_dim: int = 48
    """ViT embedding width"""
    vit_depth: int = 3
    """ViT encoder blocks"""
    vit_heads: int = 4
    """ViT attention heads"""
    vit_mlp_dim: int = 96
    """ViT MLP hidden width"""
    max_train_frames: int = 0
    """use at most this many training frames (0: all)"""
    threads: int = 1
    """torch CPU threads"""
    out_dir: str = "runs/vit"
    """where run folders go"""
    run_name: str = ""
    """run folder name (default: MODEL_seedSEED)"""
    progress: bool = True
    """show a tqdm progress bar"""


def load_split(data_dir: str | Path, split: str) -> dict[str, np.ndarray]:
    path = Path(data_dir) / f"{split}.npz"
    if not path.exists():
        raise ConfigError(f"{path}: dataset split is missing (render it: python -m ground vit-dataset --out {data_dir})")
    with np.load(path) as data:
        out = {k: data[k] for k in data.files}
    for key in ("images", "sectors", "distance_bin"):
        if key not in out:
            raise ConfigError(f"{path}: no array {key!r} in it (not a vit-dataset file)")
    return out


def build_model(config: Config):
    from models.networks_vision import TinyCNN, ViTDetector

    if config.model == "vit":
        return ViTDetector(config.vit_dim, config.vit_depth, config.vit_heads, config.vit_mlp_dim)
    if config.model == "cnn":
        return TinyCNN()
    raise ConfigError(f"--model must be 'vit' or 'cnn', got {config.model!r}")


def f1_scores(truth: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Binary F1 per column of [N, K] 0/1 arrays (1.0 where a column has no positives and none predicted)."""
    truth, predicted = truth.astype(bool), predicted.astype(bool)
    tp = (truth & predicted).sum(0)
    fp = (~truth & predicted).sum(0)
    fn = (truth & ~predicted).sum(0)
    denom = 2 * tp + fp + fn
    return np.where(denom > 0, 2 * tp / np.maximum(denom, 1), 1.0)


def metrics_of(sector_prob: np.ndarray, distance_prob: np.ndarray, sectors: np.ndarray, bins: np.ndarray) -> dict:
    from models.onnx_detector import DISTANCE_BIN_NAMES, SECTOR_NAMES

    f1 = f1_scores(sectors, sector_prob >= 0.5)  # F1 of "obstacle" per sector
    f1_free = f1_scores(1 - sectors, sector_prob < 0.5)  # F1 of "free" per sector
    predicted_bin = distance_prob.argmax(1)
    bin_f1 = f1_scores(np.eye(len(DISTANCE_BIN_NAMES))[bins], np.eye(len(DISTANCE_BIN_NAMES))[predicted_bin])
    out = {f"f1_{name}": float(v) for name, v in zip(SECTOR_NAMES, f1)}
    out.update(sector_macro_f1=float(f1.mean()), sector_two_class_macro_f1=float(((f1 + f1_free) / 2).mean()), sector_accuracy=float(((sector_prob >= 0.5) == sectors.astype(bool)).mean()),
               distance_accuracy=float((predicted_bin == bins).mean()), distance_macro_f1=float(bin_f1.mean()),
               distance_within_one_bin=float((np.abs(predicted_bin - bins) <= 1).mean()), frames=int(len(bins)))
    return out


def predict_torch(net, frames: np.ndarray, batch: int = 512) -> tuple[np.ndarray, np.ndarray]:
    import torch

    from models.onnx_detector import preprocess

    net.eval()
    sectors, distances = [], []
    with torch.no_grad():
        for i in range(0, len(frames), batch):
            s, d = net(torch.as_tensor(preprocess(frames[i:i + batch])))
            sectors.append(torch.sigmoid(s).numpy())
            distances.append(torch.softmax(d, dim=1).numpy())
    return np.concatenate(sectors), np.concatenate(distances)


def augment_batch(x, sectors, rng: np.random.Generator):
    """x [B, H, W, 3] float in [0, 1] (torch), sectors [B, 3]: mirror, channel permutation, brightness."""
    import torch

    b = x.shape[0]
    flip = torch.as_tensor(rng.uniform(size=b) < 0.5)
    x = torch.where(flip[:, None, None, None], x.flip(2), x)
    sectors = torch.where(flip[:, None], sectors.flip(1), sectors)  # left <-> right; centre stays
    perms = torch.as_tensor(np.stack([rng.permutation(3) for _ in range(b)]))
    x = torch.gather(x, 3, perms[:, None, None, :].expand(-1, x.shape[1], x.shape[2], -1))
    x = (x * torch.as_tensor(rng.uniform(0.8, 1.2, (b, 1, 1, 1)), dtype=x.dtype)).clamp(0.0, 1.0)
    return x, sectors


def train(config: Config, command: str = "") -> dict:
    """Run one training; returns the summary (also written to ``summary.json``)."""
    import torch

    from models.networks_vision import parameter_count
    from models.onnx_detector import CAMERA_RGB_V1

    rng = seed_everything(config.seed, config.threads)
    train_set, val_set, test_set = (load_split(config.data_dir, s) for s in ("train", "val", "test"))
    if config.max_train_frames:
        keep = rng.permutation(len(train_set["images"]))[: config.max_train_frames]
        train_set = {k: v[keep] for k, v in train_set.items()}
    net = build_model(config)
    run_dir = RunDir(config.out_dir, config.run_name or f"{config.model}_seed{config.seed}", config, command=command)
    images = torch.as_tensor(train_set["images"])  # uint8 [N, H, W, 3]
    sectors = torch.as_tensor(train_set["sectors"], dtype=torch.float32)
    bins = torch.as_tensor(train_set["distance_bin"], dtype=torch.long)
    n = len(images)
    steps_per_epoch = max(1, n // config.batch_size)
    total_steps = steps_per_epoch * config.epochs
    warmup = steps_per_epoch * config.warmup_epochs
    opt = torch.optim.AdamW(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: (s + 1) / max(1, warmup) if s < warmup else 0.5 * (1 + np.cos(np.pi * (s - warmup) / max(1, total_steps - warmup))))
    bce = torch.nn.BCEWithLogitsLoss()
    ce = torch.nn.CrossEntropyLoss()
    epochs_csv = run_dir.csv("epochs.csv", ["epoch", "train_loss", "val_sector_macro_f1", "val_distance_accuracy", "lr", "wall_s"])
    start = time.time()
    best = Best(floor=-1.0)  # model.pt: the epoch with the best validation sector macro F1
    bar = progress_bar(total_steps, "step", config.model, config.progress)
    for epoch in range(1, config.epochs + 1):
        net.train()
        order = torch.as_tensor(rng.permutation(n))
        losses = []
        for k in range(steps_per_epoch):
            idx = order[k * config.batch_size:(k + 1) * config.batch_size]
            x = images[idx].float() / 255.0
            y_sector = sectors[idx]
            if config.augment:
                x, y_sector = augment_batch(x, y_sector, rng)
            sector_logits, distance_logits = net(x.reshape(len(idx), -1))
            loss = bce(sector_logits, y_sector) + config.distance_weight * ce(distance_logits, bins[idx])
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            schedule.step()
            losses.append(loss.item())
            bar.update(1)
        val = metrics_of(*predict_torch(net, val_set["images"]), val_set["sectors"], val_set["distance_bin"])
        epochs_csv.write([epoch, float(np.mean(losses)), val["sector_macro_f1"], val["distance_accuracy"],
                          schedule.get_last_lr()[0], time.time() - start])
        bar.set_postfix(loss=round(float(np.mean(losses)), 4), val_f1=round(val["sector_macro_f1"], 4))
        if best.offer(val["sector_macro_f1"], {"epoch": epoch, **val}):
            run_dir.save("model.pt", {"architecture": net.architecture(), "state_dict": net.state_dict(), "config": asdict(config),
                                      "command": command, "seed": config.seed, "model": config.model,
                                      "input_spec": CAMERA_RGB_V1.to_dict(), "metrics": {"val": best.row}})
    bar.close()
    epochs_csv.close()
    checkpoint = torch.load(run_dir.path / "model.pt", weights_only=False)
    net.load_state_dict(checkpoint["state_dict"])
    test_prob = predict_torch(net, test_set["images"])
    test = metrics_of(*test_prob, test_set["sectors"], test_set["distance_bin"])
    checkpoint["metrics"]["test"] = test
    run_dir.save("model.pt", checkpoint)
    np.save(run_dir.path / "reference_frames.npy", test_set["images"][:8])
    summary = {"model": config.model, "seed": config.seed, "parameters": parameter_count(net), "best_val": best.row or {},
               "test": test, "train_frames": n, "wall_s": time.time() - start, "command": command}
    run_dir.write_json("summary.json", summary)
    plot(run_dir.path, test_prob, test_set)
    return summary


def plot(run_dir: Path, test_prob: tuple[np.ndarray, np.ndarray], test_set: dict) -> None:
    """``curves.png`` (loss, validation F1) and ``confusion.png`` (test split)."""
    from models.onnx_detector import DISTANCE_BIN_NAMES, SECTOR_NAMES

    plt = pyplot()
    ep = read_metrics(run_dir / "epochs.csv")
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    axes[0].plot(ep["epoch"], ep["train_loss"], "o-")
    axes[0].set(title="training loss", xlabel="epoch")
    axes[1].plot(ep["epoch"], ep["val_sector_macro_f1"], "o-", label="sector macro F1")
    axes[1].plot(ep["epoch"], ep["val_distance_accuracy"], "s--", label="distance-bin accuracy")
    axes[1].set(title="validation (unseen layouts)", xlabel="epoch", ylim=(0, 1.02))
    axes[1].legend()
    fig.suptitle(run_dir.name)
    save_figure(fig, run_dir / "curves.png")

    sector_prob, distance_prob = test_prob
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), gridspec_kw={"width_ratios": [1, 1, 1, 2]})
    for k, name in enumerate(SECTOR_NAMES):
        truth = test_set["sectors"][:, k].astype(int)
        pred = (sector_prob[:, k] >= 0.5).astype(int)
        matrix = np.zeros((2, 2), int)
        np.add.at(matrix, (truth, pred), 1)
        _matrix(axes[k], matrix, ["free", "obstacle"], f"{name} sector")
    nb = len(DISTANCE_BIN_NAMES)
    matrix = np.zeros((nb, nb), int)
    np.add.at(matrix, (test_set["distance_bin"], distance_prob.argmax(1)), 1)
    _matrix(axes[3], matrix, list(DISTANCE_BIN_NAMES), "nearest-distance bin")
    fig.suptitle(f"{run_dir.name}: test split (unseen layouts and colours), rows = truth, columns = prediction")
    save_figure(fig, run_dir / "confusion.png")


def _matrix(ax, matrix: np.ndarray, labels: list[str], title: str) -> None:
    ax.imshow(matrix, cmap="Blues")
    for (i, j), v in np.ndenumerate(matrix):
        ax.text(j, i, str(v), ha="center", va="center", fontsize=8, color="black" if v < matrix.max() * 0.6 else "white")
    ax.set_xticks(range(len(labels)), labels, rotation=45, fontsize=7)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_title(title, fontsize=9)


def main(argv: list[str]) -> int:
    config, command = parse_command(
        Config, argv, prog="python -m ground train-vit",
        description="Train the obstacle detector (a small ViT, or the tiny CNN baseline with --model cnn) on frames "
                    "rendered by `python -m ground vit-dataset`: per-sector obstacle presence (BCE) and the nearest "
                    "obstacle's distance bin (CE). Writes epochs.csv, summary.json (val and held-out test F1), "
                    "curves.png, confusion.png and model.pt for `python -m ground export-detector`.",
    )
    summary = train(config, command=command.strip())
    test = summary["test"]
    print(f"{config.model} ({summary['parameters']} parameters): test sector macro F1 {test['sector_macro_f1']:.3f} "
          f"(left {test['f1_left']:.3f}, centre {test['f1_centre']:.3f}, right {test['f1_right']:.3f}), "
          f"distance-bin accuracy {test['distance_accuracy']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
