"""Draw what docs/foxglove/vsc_ros_layout.json shows, from a bag, with matplotlib (Foxglove itself does not
install here): the arm from ``/robot_description`` placed by ``/tf`` at a few instants (the 3D panel), and the
plots of q with the reference q_d = q - e, the effort and the sliding surface, read by the same topic names and
fields as the layout's panels.

    python docs/foxglove/render_preview.py BAG --out docs/figures/foxglove_layout_preview.png
"""
from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402


def _read(bag: Path, signals_topic: str):
    series = {"/joint_states": [], "/effort_command": [], signals_topic: [], "/tf": []}
    description, names = "", []
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            if connection.topic not in series and connection.topic != "/robot_description":
                continue
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/robot_description":
                description = message.data
                continue
            if connection.topic == "/tf":
                stamp = message.transforms[0].header.stamp
                series["/tf"].append((stamp.sec + stamp.nanosec * 1e-9, message.transforms))
                continue
            t = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
            values = message.effort if connection.topic == "/effort_command" else message.position
            series[connection.topic].append((t, np.array(values)))
            if connection.topic == signals_topic:
                names = list(message.name)
    return description, names, series


def _segments(transforms):
    """Each link frame's origin in base_link (composing /tf as tf2 does), and the link lines parent -> child."""
    import pinocchio as pin

    poses = {"base_link": (np.eye(3), np.zeros(3))}
    pending = list(transforms)
    while pending:
        t = pending.pop(0)
        if t.header.frame_id not in poses:
            pending.append(t)
            continue
        R0, p0 = poses[t.header.frame_id]
        r, p = t.transform.rotation, t.transform.translation
        poses[t.child_frame_id] = (R0 @ pin.Quaternion(r.w, r.x, r.y, r.z).matrix(),
                                   p0 + R0 @ np.array([p.x, p.y, p.z]))
    return poses


def render(bag: Path, out: Path, signals_topic: str = "/tvsc_controller/signals", instants: int = 6) -> None:
    description, names, series = _read(bag, signals_topic)
    root = ET.fromstring(description)
    # the drawn end of each link: its <visual> cylinder along x (two_link: 0.6 m)
    tip = {}
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            xyz = [float(v) for v in visual.find("origin").get("xyz").split()]
            if xyz[0] > 0:
                tip[link.get("name")] = np.array([2 * xyz[0], 0.0, 0.0])
    figure = plt.figure(figsize=(13, 7.5))
    arm = figure.add_subplot(1, 2, 1, projection="3d")
    frames = series["/tf"]
    picks = np.linspace(0, len(frames) - 1, instants).round().astype(int)
    colours = plt.cm.viridis(np.linspace(0, 0.9, instants))
    for colour, index in zip(colours, picks):
        t, transforms = frames[index]
        poses = _segments(transforms)
        points = [poses["base_link"][1]]
        for link in [tr.child_frame_id for tr in transforms]:
            R, p = poses[link]
            points.append(p)
            if link in tip:
                points.append(p + R @ tip[link])
        points = np.array(points)
        arm.plot(points[:, 0], points[:, 1], points[:, 2], "-o", color=colour, lw=3, ms=4, label=f"t = {t:.1f} s")
        for link, (R, p) in poses.items():   # the frames' axes, as the 3D panel's transform axes
            for axis, c in zip(R.T, ("r", "g", "b")):
                arm.plot(*np.stack([p, p + 0.08 * axis]).T, color=c, lw=1)
    arm.set_xlabel("x (m)")
    arm.set_ylabel("y (m)")
    arm.set_zlabel("z (m)")
    every = np.array([p for _, transforms in frames for _, p in _segments(transforms).values()])
    reach = max(float(np.linalg.norm(every, axis=1).max()), 0.1) + max((float(np.linalg.norm(v)) for v in tip.values()),
                                                                        default=0.0)
    limits = [(-reach, reach), (-0.3 * reach, 0.3 * reach), (-0.4 * reach, reach)]
    for set_limits, (low, high) in zip((arm.set_xlim, arm.set_ylim, arm.set_zlim), limits):
        set_limits(low, high)
    arm.set_box_aspect([high - low for low, high in limits])
    arm.view_init(elev=12, azim=-75)
    arm.set_title("3D: /robot_description placed by /tf (base_link)")
    arm.legend(loc="upper left", fontsize=8)

    def stacked(topic):
        return np.array([t for t, _ in series[topic]]), np.array([v for _, v in series[topic]])

    tq, q = stacked("/joint_states")
    ts, s = stacked(signals_topic)
    te, effort = stacked("/effort_command")
    n = q.shape[1]
    error = s[:, [names.index(f"error.joint{j + 1}") for j in range(n)]]
    sigma = s[:, [names.index(f"sliding_surface.joint{j + 1}") for j in range(n)]]
    q_at = q[np.searchsorted(tq, ts).clip(0, len(tq) - 1)]
    panels = [("q and q_d = q - e (rad)", [(tq, q[:, j], f"q{j + 1}") for j in range(n)]
               + [(ts, q_at[:, j] - error[:, j], f"q_d{j + 1}") for j in range(n)]),
              ("/effort_command effort (N m)", [(te, effort[:, j], f"tau{j + 1}") for j in range(n)]),
              (f"{signals_topic} sliding_surface sigma (rad/s)", [(ts, sigma[:, j], f"sigma{j + 1}")
                                                                  for j in range(n)])]
    for row, (title, lines) in enumerate(panels):
        axes = figure.add_subplot(3, 2, 2 * row + 2)
        for t, y, label in lines:
            axes.plot(t, y, "--" if label.startswith("q_d") else "-", lw=1, label=label)
        axes.set_title(title, fontsize=10)
        axes.legend(fontsize=8, loc="upper right", ncol=2)
        axes.grid(alpha=0.3)
    axes.set_xlabel("header stamp (s)")
    figure.suptitle(f"Foxglove layout docs/foxglove/vsc_ros_layout.json, drawn with matplotlib from {bag.name}")
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=90)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/foxglove_layout_preview.png"))
    parser.add_argument("--signals", default="/tvsc_controller/signals")
    args = parser.parse_args()
    render(args.bag, args.out, args.signals)


if __name__ == "__main__":
    main()
