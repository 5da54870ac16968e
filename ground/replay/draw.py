"""``replay plot`` (one PNG) and ``replay video`` (GIF, or MP4 through OpenCV) of recorded runs.

The map comes from the scenario (the twin's ``scenario`` metadata record, or
``--scenario``), else from the twin's static ``/scene`` entity, else is left out.
matplotlib runs headless (Agg); the video reuses one figure and moves its artists, so a
frame costs one canvas draw.
"""

from __future__ import annotations

import io
import logging
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ground.replay.read import Recording, ReplayError
from ground.replay.tracks import Track, Tracks, unique_detections, yaw_of

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from models.scenario import Scenario

ROBOT_RADIUS_M = 0.0355
TRAIL_S = 10.0


def resolve_scenario(recordings: list[Recording], override: str | None) -> "Scenario | None":
    """``--scenario`` if given (errors raise), else the first file's ``scenario`` record (errors warn)."""
    from models.errors import ScenarioError
    from models.scenario import load_scenario

    if override:
        return load_scenario(override)
    for rec in recordings:
        spec = rec.scenario_spec
        if spec is None:
            continue
        name, source = spec
        for candidate in (source, name):
            if not candidate:
                continue
            try:
                return load_scenario(candidate)
            except ScenarioError:
                continue
        log.warning("%s: scenario %r (%s) cannot be loaded here; drawing the map from the recorded scene "
                    "(pass --scenario to choose)", rec.path, name, source)
    return None


def _matplotlib():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import patches

    return plt, patches


def draw_map(ax, scenario: "Scenario | None", tracks: Tracks) -> None:
    """Arena, obstacles, chargers and drop zones, in metres, on ``ax``."""
    _, patches = _matplotlib()
    from matplotlib.transforms import Affine2D

    def box(x, y, sx, sy, yaw_rad, **style):
        rect = patches.Rectangle((x - sx / 2, y - sy / 2), sx, sy, **style)
        rect.set_transform(Affine2D().rotate_around(x, y, yaw_rad) + ax.transData)
        ax.add_patch(rect)

    if scenario is not None:
        a = scenario.arena
        ax.add_patch(patches.Rectangle((0, 0), a.width_m, a.height_m, fill=False, lw=1.5, ec="0.2"))
        for zone in scenario.drop_zones:
            box(zone.x_m, zone.y_m, zone.size_x_m, zone.size_y_m, 0.0, fc=(0.3, 0.8, 0.4, 0.35), ec="none")
        for o in scenario.obstacles:
            if o.kind == "box":
                box(o.x_m, o.y_m, o.size_x_m, o.size_y_m, math.radians(o.yaw_deg), fc=o.color, ec="0.25", lw=0.5)
            else:
                ax.add_patch(patches.Circle((o.x_m, o.y_m), o.radius_m, fc=o.color, ec="0.25", lw=0.5))
        for c in scenario.chargers:
            ax.add_patch(patches.Circle((c.pose.x_m, c.pose.y_m), c.pad_radius_m, fc=(0.95, 0.8, 0.1), ec="0.3", lw=0.5))
            ax.annotate(c.id, (c.pose.x_m, c.pose.y_m), fontsize=6, ha="center", va="center")
        ax.set_xlim(-0.02, a.width_m + 0.02)
        ax.set_ylim(-0.02, a.height_m + 0.02)
    elif tracks.static_scene is not None:
        for cube in tracks.static_scene.get("cubes", []):
            p, s, c = cube["pose"]["position"], cube["size"], cube.get("color", {})
            box(p["x"], p["y"], s["x"], s["y"], yaw_of(cube["pose"]["orientation"]),
                fc=(c.get("r", 0.5), c.get("g", 0.5), c.get("b", 0.5), min(1.0, c.get("a", 1.0))), ec="0.25", lw=0.5)
        for cyl in tracks.static_scene.get("cylinders", []):
            p, s, c = cyl["pose"]["position"], cyl["size"], cyl.get("color", {})
            ax.add_patch(patches.Circle((p["x"], p["y"]), s["x"] / 2,
                                        fc=(c.get("r", 0.5), c.get("g", 0.5), c.get("b", 0.5)), ec="0.25", lw=0.5))
        ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _colors(labels: list[str]) -> dict[str, tuple]:
    plt, _ = _matplotlib()
    cmap = plt.get_cmap("tab10")
    robots = sorted({label.split(" (")[0].split(" [")[0] for label in labels})
    index = {r: i for i, r in enumerate(robots)}
    return {label: cmap(index[label.split(" (")[0].split(" [")[0]] % 10) for label in labels}


def plot(tracks: Tracks, scenario: "Scenario | None", out: Path, title: str) -> Path:
    """Trajectories over the map, state of charge over time, detections and events; one PNG."""
    plt, _ = _matplotlib()
    if not tracks.poses and not tracks.soc:
        raise ReplayError(title, "nothing to plot: no poses (foxglove.PoseInFrame) and no battery records")
    fig = plt.figure(figsize=(12, 6.5), dpi=110)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.25, 1), hspace=0.35, wspace=0.25)
    ax_map, ax_soc, ax_ev = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    draw_map(ax_map, scenario, tracks)
    colors = _colors(list(tracks.poses) + list(tracks.soc))
    for label, tr in tracks.poses.items():
        if tr.kind in ("robot", "agent", "other"):
            ax_map.plot(tr.x_m, tr.y_m, lw=1.4 if tr.kind == "robot" else 1.0, ls="-" if tr.kind == "robot" else "--",
                        color=colors[label], label=label)
            ax_map.plot(tr.x_m[0], tr.y_m[0], "o", ms=4, color=colors[label])
            ax_map.plot(tr.x_m[-1], tr.y_m[-1], "s", ms=4, color=colors[label])
        elif tr.kind == "person":
            ax_map.plot(tr.x_m, tr.y_m, lw=0.7, color="tab:blue", alpha=0.35)
    dets = unique_detections(tracks)
    if dets:
        ax_map.plot([d[1] for d in dets], [d[2] for d in dets], "x", ms=4, color="crimson", label="detections")
    for t, kind, robot_id, _detail in tracks.events:
        if kind == "collision":
            match = [tr for lb, tr in tracks.poses.items() if lb == f"robot {robot_id}"]
            if match:
                i = min(np.searchsorted(match[0].t_s, t), len(match[0].t_s) - 1)
                ax_map.plot(match[0].x_m[i], match[0].y_m[i], "*", ms=9, color="red")
    ax_map.legend(fontsize=7, loc="best")
    ax_map.set_title("trajectories (o start, \u25a1 end, * collision)", fontsize=9)
    for label, (t, soc) in tracks.soc.items():
        ax_soc.plot(t, soc * 100.0, color=colors[label], ls="-" if "(agent)" not in label else "--", label=label)
    ax_soc.set_ylabel("state of charge [%]")
    ax_soc.set_xlabel("simulated time [s]")
    ax_soc.grid(alpha=0.3)
    if tracks.soc:
        ax_soc.legend(fontsize=7)
    kinds = sorted({e[1] for e in tracks.events})
    for row, kind in enumerate(kinds):
        ts = [e[0] for e in tracks.events if e[1] == kind]
        ax_ev.plot(ts, [row] * len(ts), "|", ms=10)
    det_rows = sorted({d[3] for d in dets})
    for j, label in enumerate(det_rows):
        ts = [d[0] for d in dets if d[3] == label]
        ax_ev.plot(ts, [len(kinds) + j] * len(ts), "x", ms=5, color="crimson")
    ax_ev.set_yticks(range(len(kinds) + len(det_rows)), kinds + [f"detections {lb}" for lb in det_rows], fontsize=7)
    ax_ev.set_xlabel("simulated time [s]")
    ax_ev.set_title(f"events ({len(tracks.events)}) and new detections ({len(dets)})", fontsize=9)
    ax_ev.set_xlim(tracks.start_s, max(tracks.end_s, tracks.start_s + 1e-3))
    ax_ev.grid(alpha=0.3, axis="x")
    fig.suptitle(title, fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, format="png")
    except OSError as error:
        raise ReplayError(out, f"cannot write the plot: {error.strerror or error}") from None
    finally:
        plt.close(fig)
    return out


def _at(track: Track, t_s: float) -> int | None:
    """Index of the last pose at or before ``t_s`` (None before the first)."""
    i = int(np.searchsorted(track.t_s, t_s, side="right")) - 1
    return i if i >= 0 else None


class _FrameSink:
    """Collects RGB frames into a GIF (Pillow) or an MP4 (OpenCV's encoder)."""

    def __init__(self, out: Path, fps: float) -> None:
        self.out, self.fps = out, fps
        self.kind = out.suffix.lower().lstrip(".")
        if self.kind not in ("gif", "mp4"):
            raise ReplayError(out, "the video must end in .gif or .mp4")
        self.frames: list = []
        self.writer = None
        self.count = 0

    def add(self, rgb: np.ndarray) -> None:
        self.count += 1
        if self.kind == "gif":
            from PIL import Image

            self.frames.append(Image.fromarray(rgb).quantize(colors=128, method=Image.Quantize.MEDIANCUT))
            return
        import cv2

        if self.writer is None:
            h, w = rgb.shape[:2]
            self.writer = cv2.VideoWriter(str(self.out), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self.writer.isOpened():
                raise ReplayError(self.out, "no MP4 encoder is available in this OpenCV build; write a .gif instead")
        self.writer.write(rgb[:, :, ::-1].copy())

    def close(self) -> None:
        if self.kind == "gif" and self.frames:
            try:
                self.frames[0].save(self.out, save_all=True, append_images=self.frames[1:], loop=0,
                                    duration=max(20, round(1000 / self.fps)), disposal=1)
            except OSError as error:
                raise ReplayError(self.out, f"cannot write the GIF: {error.strerror or error}") from None
        elif self.writer is not None:
            self.writer.release()


def video(tracks: Tracks, scenario: "Scenario | None", out: Path, fps: float, speed: float | None,
          camera: bool, title: str, progress: bool = True, size_px: int = 480) -> tuple[int, float]:
    """Render the run from above; returns (frames, speed-up used)."""
    plt, patches = _matplotlib()
    from tqdm import tqdm

    movers = {lb: tr for lb, tr in tracks.poses.items() if tr.kind in ("robot", "agent", "person", "clutter", "other")}
    if not movers:
        raise ReplayError(title, "nothing to animate: no poses (foxglove.PoseInFrame) in these files")
    duration_s = max(tracks.end_s - tracks.start_s, 1e-3)
    if speed is None:
        speed = max(1.0, duration_s / 20.0)  # at most a 20 s video by default
    n_frames = max(2, int(math.ceil(duration_s / speed * fps)) + 1)
    cams = list(tracks.camera) if camera else []
    if camera and not cams:
        log.warning("--camera: no foxglove.CompressedImage frames in these files; drawing the map only")
    width_in = size_px / 100 * (1 + 0.5 * min(len(cams), 1))
    fig = plt.figure(figsize=(width_in, size_px / 100), dpi=100)
    if cams:
        grid = fig.add_gridspec(len(cams), 2, width_ratios=(2, 1))
        ax = fig.add_subplot(grid[:, 0])
        cam_axes = [fig.add_subplot(grid[i, 1]) for i in range(len(cams))]
    else:
        ax, cam_axes = fig.add_subplot(1, 1, 1), []
    draw_map(ax, scenario, tracks)
    if scenario is None:
        xs = np.concatenate([t.x_m for t in movers.values()])
        ys = np.concatenate([t.y_m for t in movers.values()])
        ax.set_xlim(xs.min() - 0.1, xs.max() + 0.1)
        ax.set_ylim(ys.min() - 0.1, ys.max() + 0.1)
    ax.set_xlabel("")
    ax.set_ylabel("")
    ax.tick_params(labelsize=6)
    colors = _colors(list(movers))
    artists = {}
    for label, tr in movers.items():
        color = colors[label] if tr.kind in ("robot", "agent", "other") else ("tab:blue" if tr.kind == "person" else "red")
        radius = ROBOT_RADIUS_M if tr.kind in ("robot", "agent", "other") else (0.05 if tr.kind == "person" else 0.01)
        trail, = ax.plot([], [], lw=1.0, color=color, alpha=0.6, ls="--" if tr.kind == "agent" else "-")
        body = patches.Circle((np.nan, np.nan), radius, fc=color if tr.kind != "agent" else "none", ec=color,
                              alpha=0.9, lw=1.0)
        ax.add_patch(body)
        heading, = ax.plot([], [], lw=1.2, color="k")
        artists[label] = (tr, trail, body, heading, radius)
    clock = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", fontsize=8,
                    bbox={"fc": "white", "alpha": 0.7, "ec": "none"})
    ax.set_title(title, fontsize=8)
    cam_images = []
    for cax, label in zip(cam_axes, cams):
        cax.set_axis_off()
        cax.set_title(label, fontsize=7)
        cam_images.append(cax.imshow(np.zeros((8, 8, 3), np.uint8)))
    fig.tight_layout()
    sink = _FrameSink(out, fps)
    decoded: dict[tuple[str, int], np.ndarray] = {}
    try:
        for k in tqdm(range(n_frames), desc=f"render {out.name}", unit="frame", disable=not progress, file=sys.stderr):
            t = tracks.start_s + min(k * speed / fps, duration_s)
            for tr, trail, body, heading, radius in artists.values():
                i = _at(tr, t)
                if i is None:
                    body.set_center((np.nan, np.nan))
                    continue
                j0 = int(np.searchsorted(tr.t_s, t - TRAIL_S))
                trail.set_data(tr.x_m[j0:i + 1], tr.y_m[j0:i + 1])
                x, y, yaw = tr.x_m[i], tr.y_m[i], tr.yaw_rad[i]
                body.set_center((x, y))
                heading.set_data([x, x + radius * math.cos(yaw)], [y, y + radius * math.sin(yaw)])
            done = sum(1 for e in tracks.events if e[1] == "task_done" and e[0] <= t)
            clock.set_text(f"t = {t:7.2f} s   x{speed:.3g}" + (f"   tasks done {done}" if done else ""))
            for image, label in zip(cam_images, cams):
                frames = tracks.camera[label]
                times = [f[0] for f in frames]
                i = int(np.searchsorted(times, t, side="right")) - 1
                if i >= 0 and (label, i) not in decoded:
                    decoded[(label, i)] = _decode_jpeg(frames[i][1], label, frames[i][0])
                if i >= 0:
                    image.set_data(decoded[(label, i)])
                    image.set_extent((0, decoded[(label, i)].shape[1], decoded[(label, i)].shape[0], 0))
            fig.canvas.draw()
            sink.add(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
    finally:
        plt.close(fig)
        sink.close()
    return sink.count, speed


def _decode_jpeg(data: bytes, label: str, t_s: float) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    except (UnidentifiedImageError, OSError) as error:
        raise ReplayError(label, f"camera frame at {t_s:.3f} s is not a readable image: {error}") from None
