"""Matplotlib rendering of states and episodes (no JAX in here; arrays are converted)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxswarm.env.types import EnvParams, EnvState

CAMP_COLOURS = ("tab:red", "tab:blue")
DEAD_COLOUR = "0.6"


def _take(state: EnvState, t: int | None) -> dict[str, np.ndarray]:
    fields = ("pos", "heading", "roll", "speed", "alive", "t")
    arrays = {f: np.asarray(getattr(state, f)) for f in fields}
    if t is not None:
        arrays = {f: a[t] for f, a in arrays.items()}
    return arrays


def draw_state(
    ax,
    state: EnvState,
    params: EnvParams,
    n_red: int,
    *,
    t: int | None = None,
    ever_alive: np.ndarray | None = None,
    show_radar: bool = True,
    show_cones: bool = True,
    trails: np.ndarray | None = None,
    title: str | None = None,
) -> None:
    """Draws one state on a matplotlib Axes.

    Alive UAVs: an arrow along the heading in the camp's colour, the catch cone (a wedge of
    radius catch_range and half-angle catch_angle) and a faint radar circle. UAVs removed
    during the episode are grey crosses at the position where they were removed.

    Args:
        state: one state, or a stacked trajectory with `t` selecting the step.
        ever_alive: bool[n] UAVs to draw even when dead (default: all).
        trails: optional f32[T, n, 2] past positions drawn as thin lines.
    """
    s = _take(state, t)
    n = s["pos"].shape[0]
    team = np.arange(n) >= n_red
    if trails is not None:
        for i in range(n):
            colour = CAMP_COLOURS[int(team[i])]
            ax.plot(trails[:, i, 0], trails[:, i, 1], lw=0.6, alpha=0.5, color=colour)
    for i in range(n):
        x, y = s["pos"][i]
        if not s["alive"][i]:
            if ever_alive is None or ever_alive[i]:
                ax.plot(x, y, marker="x", color=DEAD_COLOUR, ms=6)
            continue
        colour = CAMP_COLOURS[int(team[i])]
        _draw_uav(ax, x, y, s["heading"][i], colour, params, show_radar, show_cones)
    _draw_arena(ax, params)
    n_red_alive = int(s["alive"][:n_red].sum())
    n_blue_alive = int(s["alive"][n_red:].sum())
    ax.set_title(
        title or f"t = {int(s['t'])}   red {n_red_alive}   blue {n_blue_alive}", fontsize=9
    )
    ax.tick_params(labelsize=7)


def _draw_uav(ax, x, y, psi, colour, params: EnvParams, show_radar: bool, show_cones: bool):
    """One alive UAV: its radar circle, its catch cone and an arrow along its heading."""
    from matplotlib.patches import Circle, Wedge

    catch_range = float(np.asarray(params.catch_range))
    catch_deg = np.degrees(float(np.asarray(params.catch_angle)))
    if show_radar:
        radar = float(np.asarray(params.radar_range))
        ax.add_patch(Circle((x, y), radar, fill=False, lw=0.3, alpha=0.25, color=colour))
    if show_cones:
        d = np.degrees(psi)
        cone = Wedge((x, y), catch_range, d - catch_deg, d + catch_deg, alpha=0.18, lw=0)
        cone.set_color(colour)
        ax.add_patch(cone)
    arrow = 0.6 * catch_range
    ax.arrow(
        x,
        y,
        arrow * np.cos(psi),
        arrow * np.sin(psi),
        width=4,
        head_width=25,
        length_includes_head=True,
        color=colour,
    )


def _draw_arena(ax, params: EnvParams) -> None:
    """The arena's square (when there is one) and the axes' limits and labels."""
    half = float(np.asarray(params.arena_half_size))
    if half > 0:
        ax.plot(
            [-half, half, half, -half, -half], [-half, -half, half, half, -half], color="k", lw=0.8
        )
        ax.set_xlim(-1.05 * half, 1.05 * half)
        ax.set_ylim(-1.05 * half, 1.05 * half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)


def save_frame(path: str, state: EnvState, params: EnvParams, n_red: int, **kwargs) -> None:
    """Writes one state as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
    draw_state(ax, state, params, n_red, **kwargs)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def save_snapshots(
    path: str,
    states: EnvState,
    params: EnvParams,
    n_red: int,
    times: Sequence[int],
    *,
    title: str | None = None,
) -> None:
    """A grid of snapshots of a stacked trajectory at the given steps (paper Fig. 4), under
    an optional figure title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(3, len(times))
    rows = -(-len(times) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), dpi=100, squeeze=False)
    pos = np.asarray(states.pos)
    for ax, t in zip(axes.flat, times):
        draw_state(ax, states, params, n_red, t=t, show_radar=False, trails=pos[: t + 1])
    for ax in list(axes.flat)[len(times) :]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def animation_format(wanted: str = "auto") -> str:
    """ "mp4" or "gif" for `wanted` ("auto": MP4 where matplotlib finds ffmpeg, its
    `animation.ffmpeg_path`, else GIF); ValueError for MP4 without ffmpeg."""
    from matplotlib.animation import FFMpegWriter

    if wanted == "gif":
        return "gif"
    if FFMpegWriter.isAvailable():
        return "mp4"
    if wanted == "mp4":
        raise ValueError(
            "--format mp4 needs ffmpeg (on PATH, or matplotlib's animation.ffmpeg_path); "
            "--format gif needs nothing"
        )
    return "gif"


def save_animation(
    path: str,
    states: EnvState,
    params: EnvParams,
    n_red: int,
    *,
    length: int | None = None,
    fps: int = 10,
    every: int = 1,
    dpi: int = 80,
    title: str | None = None,
) -> int:
    """Writes a stacked trajectory (EnvState with a leading time axis) as an animation of every
    `every`-th step (the last one always shown), 6 x 6 inches at `dpi`: MP4 (H.264, through
    ffmpeg) for a path ending in .mp4, GIF otherwise. Each frame's title is `title`, if
    given, above the step and the UAVs alive.

    Returns:
        The number of frames written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    pos = np.asarray(states.pos)
    steps = pos.shape[0] if length is None else min(pos.shape[0], length + 1)
    frames = sorted(set(range(0, steps, max(every, 1))) | {steps - 1})
    alive = np.asarray(states.alive)
    fig, ax = plt.subplots(figsize=(6, 6), dpi=dpi)
    images = []
    for t in frames:  # one draw a frame; the axes are kept and only the last frame's artists go
        for artist in [*ax.patches, *ax.lines]:
            artist.remove()
        status = f"t = {t}   red {alive[t, :n_red].sum()}   blue {alive[t, n_red:].sum()}"
        frame_title = f"{title}\n{status}" if title else None
        draw_state(
            ax, states, params, n_red, t=t, trails=pos[max(0, t - 20) : t + 1], title=frame_title
        )
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    if path.endswith(".mp4"):
        _write_mp4(path, images, fps)
    else:
        gif = [Image.fromarray(image) for image in images]
        gif[0].save(path, save_all=True, append_images=gif[1:], duration=round(1000 / fps), loop=0)
    return len(frames)


def _write_mp4(path: str, images: list[np.ndarray], fps: int) -> None:
    """RGB frames to an H.264 MP4 through matplotlib's ffmpeg writer."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter

    height, width, _ = images[0].shape
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    shown = ax.imshow(images[0])
    writer = FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    with writer.saving(fig, path, dpi=100):
        for image in images:
            shown.set_data(image)
            writer.grab_frame()
    plt.close(fig)
