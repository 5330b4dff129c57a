"""The arm's motion from a recorded run, drawn headless (matplotlib, Agg): ``vsc-ros animate BAG``.

Forward kinematics of the recorded joint angles q(t), and of the reference q_ref(t) as a ghost, through the
run's own arm model (Pinocchio; MuJoCo is not needed, so every arm is drawn): the points drawn are the base,
each joint's origin, and a tip at twice the last link's centre of mass from its joint (a URDF gives no link
length; on the two-link arm that is the 0.6 m link end). The printed two-link arm (a closed form, no frames)
is drawn with ``two_link_urdf``, the physical arm it rounds. A planar arm (every point stays in the x-z
plane) is drawn in x-z, any other in 3-D.

Outputs by extension: ``.gif`` (Pillow, matplotlib's dependency), ``.mp4`` (needs ffmpeg on PATH), ``.png``
(a strip of ``strip_frames`` frames side by side, for a README).

``renderer="mujoco"``: the same frames rendered by MuJoCo's offscreen renderer (EGL or OSMesa, chosen by
``MUJOCO_GL`` before MuJoCo is imported) from :func:`vsc_ros.core.mujoco_plant.visual_model`: capsules along
the links, the reference as a translucent ghost arm; joint angles still from the bag. Arms MuJoCo refuses as
bodies (the link-frame PUMA) cannot be drawn this way.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

FORMATS = (".gif", ".mp4", ".png")
#: ``--fps`` at most (a GIF's frame delay is counted in 1/100 s; a video's rate beyond this shows nothing more)
MAX_FPS = 120.0
#: frames of one animation at most (about 25 fps over 10 minutes of run time), checked before any is drawn
MAX_FRAMES = 15000
#: frames of a PNG strip at most (each is 2.4 in wide)
MAX_STRIP_FRAMES = 50


def check_options(fps: float, strip_frames: int) -> None:
    """ValueError naming an ``fps`` or ``strip_frames`` out of range (before anything is read or drawn)."""
    if not (isinstance(fps, (int, float)) and 0 < fps <= MAX_FPS):   # also nan
        raise ValueError(f"--fps {fps:g}: give frames per second > 0 and <= {MAX_FPS:g}")
    if not 1 <= strip_frames <= MAX_STRIP_FRAMES:
        raise ValueError(f"--frames {strip_frames}: give 1 to {MAX_STRIP_FRAMES} frames for the strip")


def kinematic_arm(params: dict):
    """The run's arm model with frames (a :class:`~vsc_ros.core.models.pinocchio_arm.PinocchioArm`)."""
    from vsc_ros.core.models import make_arm
    from vsc_ros.core.models.pinocchio_arm import PinocchioArm
    from vsc_ros.scenarios import build_arm

    arm = build_arm(params, nominal=True)
    return arm if isinstance(arm, PinocchioArm) else make_arm("two_link_urdf")


def chain_points(arm, q: np.ndarray) -> np.ndarray:
    """(samples, n + 2, 3): base, the n joint origins, the tip, in the base frame, for q of shape (samples, n)."""
    import pinocchio as pin

    model, data = arm.model, arm.model.createData()
    tip_lever = 2.0 * np.array(model.inertias[model.njoints - 1].lever)
    out = np.empty((len(q), model.njoints + 1, 3))
    for k, angles in enumerate(np.asarray(q, dtype=float)):
        pin.forwardKinematics(model, data, angles)
        out[k, 0] = 0.0
        for j in range(1, model.njoints):
            out[k, j] = data.oMi[j].translation
        out[k, -1] = data.oMi[model.njoints - 1].act(tip_lever)
    return out


def frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Sample indices one frame period (1 / fps) apart, from the first sample to the last."""
    times = np.arange(t[0], t[-1] + 1e-12, 1.0 / fps)
    return np.unique(np.clip(np.searchsorted(t, times), 0, len(t) - 1))


def _axes_setup(figure, points, planar: bool, count: int):
    """``count`` axes with equal limits around every point of the run."""
    low, high = points.reshape(-1, 3).min(axis=0), points.reshape(-1, 3).max(axis=0)
    centre, half = (low + high) / 2, max(float(np.max(high - low)) / 2 * 1.1, 0.05)
    axes = []
    for i in range(count):
        if planar:
            ax = figure.add_subplot(1, count, i + 1)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[2] - half, centre[2] + half)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("z (m)")
        else:
            ax = figure.add_subplot(1, count, i + 1, projection="3d")
            for axis, c in zip("xyz", centre):
                getattr(ax, f"set_{axis}lim")(c - half, c + half)
                getattr(ax, f"set_{axis}label")(f"{axis} (m)")
        axes.append(ax)
    return axes


def _draw(ax, actual, ghost, planar: bool, title: str):
    """Lines for one frame: the reference ghost (dashed, faint) under the arm."""
    ax.set_title(title, fontsize=8)
    pick = (lambda p: (p[:, 0], p[:, 2])) if planar else (lambda p: (p[:, 0], p[:, 1], p[:, 2]))
    (ghost_line,) = ax.plot(*pick(ghost), "--o", color="0.6", alpha=0.6, lw=2, ms=3, label="reference")
    (arm_line,) = ax.plot(*pick(actual), "-o", color="tab:blue", lw=3, ms=5, label="arm")
    return arm_line, ghost_line, pick


def mujoco_frames(arm, q, q_ref, indices, points, width: int = 400, height: int = 320) -> list[np.ndarray]:
    """RGB images (height, width, 3) of samples ``indices`` by MuJoCo's renderer, the camera on every point."""
    import mujoco

    from vsc_ros.core.mujoco_plant import visual_model

    model = visual_model(arm.model)
    data = mujoco.MjData(model)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as error:  # no EGL / OSMesa, or MUJOCO_GL set too late
        raise ValueError(f"MuJoCo's offscreen renderer is not available here ({type(error).__name__}: "
                         f"{str(error).splitlines()[0] if str(error) else ''}): set MUJOCO_GL=egl or osmesa, "
                         "or draw with --renderer matplotlib") from None
    low, high = points.reshape(-1, 3).min(axis=0), points.reshape(-1, 3).max(axis=0)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (low + high) / 2
    camera.distance = 1.7 * max(float(np.max(high - low)), 0.2)
    camera.azimuth, camera.elevation = 90.0, -15.0
    n = q.shape[1]
    images = []
    try:
        for k in indices:
            data.qpos[:n], data.qpos[n:] = q[k], q_ref[k]
            mujoco.mj_kinematics(model, data)
            renderer.update_scene(data, camera)
            images.append(renderer.render().copy())
    finally:
        renderer.close()
    return images


def _save_images(images: list[np.ndarray], out: Path, fps: float) -> None:
    from PIL import Image

    frames = [Image.fromarray(image) for image in images]
    if out.suffix == ".png":
        Image.fromarray(np.concatenate(images, axis=1)).save(out)
    elif out.suffix == ".gif":
        frames[0].save(out, save_all=True, append_images=frames[1:], duration=int(round(1000 / fps)), loop=0)
    else:
        raise ValueError(f"{out}: the MuJoCo renderer writes .gif or .png")


def animate_run(run, out: str | Path, fps: float = 25.0, strip_frames: int = 6, dpi: int = 80,
                renderer: str = "matplotlib") -> Path:
    """Write the animation (or the frame strip) of ``run`` (:class:`~vsc_ros.analysis.run_data.RunData`) to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    from vsc_ros.core.output_files import staged_path

    check_options(fps, strip_frames)
    out = Path(out)
    if out.suffix not in FORMATS:
        raise ValueError(f"{out}: the format is chosen by the extension, one of {', '.join(FORMATS)}")
    if out.suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(f"{out}: mp4 needs ffmpeg on PATH, and there is none here: write a .gif instead")
    if renderer == "mujoco" and out.suffix not in (".gif", ".png"):
        raise ValueError(f"{out}: the MuJoCo renderer writes .gif or .png")
    if len(run.t) < 1:
        raise ValueError("the run has no samples to draw")
    frames = int((run.t[-1] - run.t[0]) * fps) + 1
    if out.suffix != ".png" and frames > MAX_FRAMES:
        raise ValueError(f"--fps {fps:g}: {frames} frames over the run's {run.t[-1] - run.t[0]:g} s, more than the "
                         f"{MAX_FRAMES} an animation may have: lower --fps")
    with staged_path(out) as staged:   # only a regular file or a new one is replaced (vsc_ros.core.output_files)
        _animate(run, staged, fps, strip_frames, dpi, renderer)
    return out


def _animate(run, out: Path, fps: float, strip_frames: int, dpi: int, renderer: str) -> None:
    """:func:`animate_run` into ``out`` (the staged file: its extension chooses the format)."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    arm = kinematic_arm(run.params)
    actual, ghost = chain_points(arm, run.q), chain_points(arm, run.q_ref)
    planar = bool(np.all(np.abs(np.concatenate([actual, ghost])[:, :, 1]) < 1e-9))
    label = f"{run.scenario} ({run.controller})"
    if renderer == "mujoco":
        indices = (np.unique(np.linspace(0, len(run.t) - 1, max(strip_frames, 1)).round().astype(int))
                   if out.suffix == ".png" else frame_indices(run.t, fps))
        _save_images(mujoco_frames(arm, run.q, run.q_ref, indices, np.concatenate([actual, ghost])), out, fps)
        return
    if out.suffix == ".png":
        indices = np.unique(np.linspace(0, len(run.t) - 1, max(strip_frames, 1)).round().astype(int))
        figure = plt.figure(figsize=(2.4 * len(indices), 2.8))
        for ax, k in zip(_axes_setup(figure, np.concatenate([actual, ghost]), planar, len(indices)), indices):
            _draw(ax, actual[k], ghost[k], planar, f"t = {run.t[k] - run.t[0]:.2f} s")
        figure.suptitle(label + ": arm (blue), reference (grey, dashed)", fontsize=9)
        figure.tight_layout()
        figure.savefig(out, dpi=dpi)
        plt.close(figure)
        return
    indices = frame_indices(run.t, fps)
    figure = plt.figure(figsize=(4.5, 4.5))
    (ax,) = _axes_setup(figure, np.concatenate([actual, ghost]), planar, 1)
    arm_line, ghost_line, pick = _draw(ax, actual[indices[0]], ghost[indices[0]], planar, label)
    ax.legend(loc="upper right", fontsize=7)
    clock = ax.text2D(0.02, 0.95, "", transform=ax.transAxes) if not planar else ax.text(
        0.02, 0.95, "", transform=ax.transAxes)

    def update(k):
        for line, points in ((arm_line, actual[k]), (ghost_line, ghost[k])):
            coordinates = pick(points)
            line.set_data(coordinates[0], coordinates[1])
            if not planar:
                line.set_3d_properties(coordinates[2])
        clock.set_text(f"t = {run.t[k] - run.t[0]:.2f} s")
        return arm_line, ghost_line, clock

    animation = FuncAnimation(figure, update, frames=indices, blit=False)
    writer = PillowWriter(fps=fps) if out.suffix == ".gif" else FFMpegWriter(fps=fps)
    animation.save(out, writer=writer, dpi=dpi)
    plt.close(figure)
