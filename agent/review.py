"""Episode review: a Rerun recording of every episode, and reading it back.

What one recording (`site/recordings/<episode>.rrd`, timeline `step`) holds:

    camera                   the robot's image (JPEG)
    goal                     the goal image (static)
    map/odometry             the robot's position by odometry (one point a step; the whole
                             path as a line strip at the end)
    map/waypoint             P(o_t, o_w): an arrow from the robot to the predicted waypoint
    nav/localized_image      the remembered image o_t was localized to (when it changes)
    nav/state                localized node, scope, waypoint, planned path (node ids)
    plots/to_goal            T(o_t, o_G) in steps; plots/plan_cost, plots/step_ms
    plots/linear, angular    the commands
    events                   start, collision, goal reached / timeout / stuck, model swap
    truth/path, truth/plan   sim only, ground truth: the true path and the planned nodes' true
                             positions (the method never sees them)

Rerun writes the file as it goes; it is named `.<uuid>.rrd` until the episode is saved and
then renamed to its episode id, so a killed run leaves no file that claims an episode.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import rerun as rr

TIMELINE = "step"


class Recorder:
    """One episode's recording. `step()` from the control loop, `close(episode_id)` after
    the episode is saved (or `discard()`)."""

    def __init__(
        self,
        directory: str | Path,
        title: str,
        goal_image: np.ndarray | None = None,
        node_image=None,
        node_truth=None,
        jpeg_quality: int = 75,
    ):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.tmp = self.dir / f".{uuid.uuid4().hex}.rrd"
        self.rec = rr.RecordingStream("ving", recording_id=uuid.uuid4().hex)
        self.rec.save(str(self.tmp))
        self.rec.send_recording_name(title)
        self.q = jpeg_quality
        self.node_image, self.node_truth = node_image, node_truth
        self.k = 0
        self.odo: list = []
        self.truth: list = []
        self._last_node = None
        if goal_image is not None:
            self.rec.log("goal", rr.Image(goal_image).compress(jpeg_quality=self.q), static=True)
        self.event("start", "INFO")

    def _time(self) -> None:
        self.rec.set_time(TIMELINE, sequence=self.k)

    def event(self, text: str, level: str = "INFO") -> None:
        self._time()
        self.rec.log("events", rr.TextLog(text, level=level))

    def step(self, obs, info=None, command=None, truth_pose=None) -> None:
        """One control step: what the robot saw, where odometry puts it, what ViNG decided."""
        self._time()
        rr_ = self.rec
        rr_.log("camera", rr.Image(obs.image).compress(jpeg_quality=self.q))
        x, y, th = (float(v) for v in obs.odometry)
        self.odo.append((x, y))
        rr_.log("map/odometry", rr.Points2D([[x, y]], radii=0.15, colors=[40, 120, 255]))
        if obs.collision:
            rr_.log("events", rr.TextLog("collision", level="WARN"))
        if truth_pose is not None:
            self.truth.append((float(truth_pose[0]), float(truth_pose[1])))
            rr_.log("truth/path", rr.Points2D([self.truth[-1]], radii=0.15, colors=[0, 170, 0]))
        if info is not None:
            v, w = info.linear, info.angular
            dx, dy = float(info.pose[0]), float(info.pose[1])
            c, s = math.cos(th), math.sin(th)
            rr_.log(
                "map/waypoint",
                rr.Arrows2D(origins=[[x, y]], vectors=[[c * dx - s * dy, s * dx + c * dy]]),
            )
            path = [str(n) for n in info.path]
            rr_.log(
                "nav/state",
                rr.AnyValues(
                    localized=int(info.localized),
                    scope=info.scope,
                    waypoint=str(info.waypoint),
                    path=" ".join(path),
                    pose=[dx, dy, float(info.pose[2])],
                ),
            )
            rr_.log("plots/to_goal", rr.Scalars(float(info.to_goal)))
            rr_.log("plots/plan_cost", rr.Scalars(min(float(info.plan_cost), 1e4)))
            rr_.log("plots/step_ms", rr.Scalars(float(info.timings.get("step_ms", 0.0))))
            if info.localized != self._last_node and self.node_image is not None:
                img = self.node_image(int(info.localized))
                if img is not None:
                    rr_.log("nav/localized_image", rr.Image(img).compress(jpeg_quality=self.q))
                self._last_node = info.localized
            if self.node_truth is not None:
                pts = [self.node_truth[n] for n in info.path if n in self.node_truth]
                if len(pts) >= 2:
                    rr_.log("truth/plan", rr.LineStrips2D([pts], colors=[0, 170, 0]))
        else:
            v, w = command if command is not None else (0.0, 0.0)
        rr_.log("plots/linear", rr.Scalars(float(v)))
        rr_.log("plots/angular", rr.Scalars(float(w)))
        self.k += 1

    def finish(self, outcome: str) -> None:
        self._time()
        level = "INFO" if outcome in ("reached", "completed") else "WARN"
        self.rec.log("events", rr.TextLog(f"outcome: {outcome}", level=level))
        if len(self.odo) >= 2:
            self.rec.log("map/odometry_path", rr.LineStrips2D([self.odo], colors=[40, 120, 255]))
        if len(self.truth) >= 2:
            self.rec.log("truth/path_line", rr.LineStrips2D([self.truth], colors=[0, 170, 0]))

    def close(self, episode_id: int) -> Path:
        """The episode is saved: the recording becomes `<episode_id>.rrd`."""
        self.rec.flush()
        self.rec.disconnect()
        out = self.dir / f"{episode_id}.rrd"
        os.replace(self.tmp, out)
        return out

    def discard(self) -> None:
        self.rec.disconnect()
        self.tmp.unlink(missing_ok=True)


# reading back ----------------------------------------------------------------------------
def read(path: str | Path) -> dict[str, list]:
    """Every row of a recording by entity path: {entity: [{column: value, ...}, ...]}, rows in
    `step` order. Through Rerun's own reader (its RRD reader is marked experimental in 0.33;
    `rerun.recording.load_recording`, the stable one before it, is deprecated)."""
    import rerun.experimental as rrx

    try:
        chunks = list(rrx.RrdReader(str(path)).stream())
    except Exception as e:  # a truncated or foreign file
        raise ValueError(f"{path} is not a readable Rerun recording ({e})") from None
    out: dict[str, list] = {}
    for c in chunks:
        tbl = c.to_record_batch().to_pylist()
        out.setdefault(str(c.entity_path), []).extend(tbl)
    for rows in out.values():
        rows.sort(key=lambda r: r.get(TIMELINE) if r.get(TIMELINE) is not None else -1)
    return out


def scalars(content: dict, entity: str) -> np.ndarray:
    return np.array(
        [r["Scalars:scalars"][0] for r in content.get(f"/{entity}", [])], dtype=np.float64
    )


def points(content: dict, entity: str) -> np.ndarray:
    rows = content.get(f"/{entity}", [])
    return np.array([r["Points2D:positions"][0] for r in rows], np.float64).reshape(-1, 2)


def events(content: dict) -> list[str]:
    return [r["TextLog:text"][0] for r in content.get("/events", [])]


def images(content: dict, entity: str) -> list[np.ndarray]:
    import cv2

    out = []
    for r in content.get(f"/{entity}", []):
        blob = r.get("EncodedImage:blob")
        if blob:
            img = cv2.imdecode(np.asarray(blob[0], np.uint8), cv2.IMREAD_COLOR)
            out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return out


def picture(path: str | Path) -> np.ndarray:
    """A still of a review, drawn from the recording's content read back: first and last
    camera frames and the goal, the odometry (blue) and true (green) paths, T to the goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = read(path)
    cams, goal = images(c, "camera"), images(c, "goal")
    fig = plt.figure(figsize=(12, 6.5), dpi=90)
    gs = fig.add_gridspec(2, 3)
    for k, (title, img) in enumerate(
        (
            ("start (camera)", cams[0] if cams else None),
            ("end (camera)", cams[-1] if cams else None),
            ("goal", goal[0] if goal else None),
        )
    ):
        ax = fig.add_subplot(gs[0, k])
        ax.set_title(title)
        ax.axis("off")
        if img is not None:
            ax.imshow(img)
    ax = fig.add_subplot(gs[1, 0:2])
    t = scalars(c, "plots/to_goal")
    ax.plot(t, label="T(o_t, o_G), steps")
    ax.plot(scalars(c, "plots/linear") * 10, label="linear command x10", alpha=0.6)
    ax.set_xlabel("step")
    ax.legend(loc="upper right")
    ax.set_title(" | ".join(events(c))[-110:])
    ax = fig.add_subplot(gs[1, 2])
    odo, tru = points(c, "map/odometry"), points(c, "truth/path")
    if len(tru):  # odometry starts at 0 in its own frame: put it on the true start for the eye
        th0 = 0.0
        if len(tru) > 3:
            d = tru[3] - tru[0]
            e = odo[3] - odo[0]
            th0 = math.atan2(d[1], d[0]) - math.atan2(e[1], e[0])
        r = np.array([[math.cos(th0), -math.sin(th0)], [math.sin(th0), math.cos(th0)]])
        ax.plot(*tru.T, color="green", label="true path (sim)")
        odo = odo @ r.T + tru[0]
    ax.plot(*odo.T, color="tab:blue", label="odometry")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return rgb


def open_viewer(path: Path, web: bool = False) -> subprocess.Popen:
    """The Rerun viewer on a recording: native, or served to a browser with `web`."""
    cmd = [sys.executable, "-m", "rerun", str(path)]
    if web:
        cmd.insert(3, "--serve-web")
    return subprocess.Popen(cmd)


def save_copy(path: Path, out: str | Path) -> Path:
    out = Path(out)
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.copyfile(path, tmp)
    os.replace(tmp, out)
    return out
