"""Driving to goals on a site: one trip is one recorded navigation episode.

`Trips` loads a site's newest graph and the checkpoint it was built with once, then drives a
robot to goal after goal (`ving navigate`, missions, practice). Every trip is saved as an
episode in the site's LeRobot dataset, with its outcome in the index and a Rerun recording
in `site/recordings/<episode>.rrd`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.collect import open_site, save_truth
from agent.navigate import GoalNotLocalized, Navigator, WaypointController
from agent.review import Recorder
from agent.run import NavResult, drive, looked_text
from configs.schema import VingConfig


@dataclass
class Trip:
    episode_id: int | None
    result: NavResult | None  # None when the goal could not be localized
    arrival: np.ndarray | None  # the last camera image
    error: str = ""
    recording: str = ""


class Trips:
    def __init__(self, root, robot, config: VingConfig, graph: str | None = None):
        from agent.maps import node_positions
        from learner.graphs import graph_path
        from memory import graph as graph_io
        from memory.frames import FrameCache
        from models import checkpoint as ckpt_io

        self.robot, self.config = robot, config
        self.handle = open_site(root, robot, config)
        self.graph_dir = graph_path(root, graph)
        self.g, self.emb, self.meta = graph_io.load(self.graph_dir)
        self.ckpt = ckpt_io.load(
            self.meta["checkpoint_path"], expect=config.model, camera=ckpt_io.camera_of(config)
        )
        rb = config.sim.robot
        self.ctl = WaypointController(config.nav, rb.max_linear, rb.max_angular, robot.rate_hz)
        from agent.geometry import for_site

        geo, node_features = for_site(config, self.handle.store, self.g, self.graph_dir)
        self.nav = Navigator(
            self.ckpt.model, self.g, self.emb, config.nav, self.ctl, geo, node_features
        )
        self.sim = hasattr(robot, "ground_truth")
        self.node_truth = node_positions(self.handle.site, self.g) if self.sim else None
        self._frames = FrameCache(
            self.handle.store, (self.ckpt.config.width, self.ckpt.config.height)
        )

    def node_image(self, node: int) -> np.ndarray | None:
        try:
            return self._frames.node_image(self.g, node)
        except Exception:  # a review picture is not worth failing a trip for
            return None

    def go(
        self,
        goal_image: np.ndarray | None = None,
        node: int | None = None,
        kind: str = "navigate",
        label: str = "",
        goal_id: int | None = None,
        mission_id: int | None = None,
        record: bool = True,
        info: dict | None = None,
        events: tuple = (),
        look: bool = True,
    ) -> Trip:
        """Drive from where the robot is to the goal; save the episode whatever the outcome.
        A goal that matches no remembered place raises GoalNotLocalized before moving."""
        robot = self.robot
        self.nav.set_goal(goal_image, node=node)
        if goal_image is None:
            goal_image = self.node_image(node)
        rec = None
        if record:
            rec = Recorder(
                self.handle.site.recordings,
                f"{kind} to {label or node}",
                goal_image=goal_image,
                node_image=self.node_image,
                node_truth=self.node_truth,
            )
            for e in events:  # e.g. a model swap before this episode
                rec.event(e)
        ep = self.handle.store.begin(
            kind,
            place=getattr(robot, "place", None),
            seed=getattr(robot, "seed", None),
            driver="ving",
            conditions=getattr(robot, "conditions", None),
            model_id=self.ckpt.id,
            graph_id=self.meta["id"],
            goal_id=goal_id,
            mission_id=mission_id,
        )
        truth = []  # sim only: the true pose at each saved frame, for maps and review
        if self.sim:
            add = ep.add

            def add_with_truth(image, state, action):
                add(image, state, action)
                truth.append(robot.ground_truth().pose())

            ep.add = add_with_truth

        def on_step(obs, info):
            if rec is not None:
                rec.step(obs, info, truth_pose=robot.ground_truth().pose() if self.sim else None)

        try:
            r = drive(robot, self.nav, self.config.nav, episode=ep, on_step=on_step, look=look)
        except BaseException:
            ep.discard()
            if rec is not None:
                rec.discard()
            raise
        if rec is not None:
            if r.looked:  # its turning frames are in the episode, not in the recording's steps
                rec.event(looked_text(r.looked))
            rec.finish(r.outcome)
        p95 = float(np.percentile(r.step_ms, 95)) if r.step_ms else 0.0
        arrival = ep.images[-1] if ep.images else None  # the last frame recorded
        eid = ep.save(
            outcome=r.outcome,
            path_length=round(r.path_length, 2),
            collisions=r.collisions,
            info={
                **(info or {}),
                "goal": label,
                "to_goal": round(r.to_goal, 2),
                "step_ms_p95": round(p95, 2),
                **({"looked": r.looked} if r.looked else {}),
                **({"fault": r.fault} if r.fault else {}),
            },
        )
        if truth:
            save_truth(self.handle, eid, np.array(truth))
        path = ""
        if rec is not None:
            path = str(rec.close(eid))
            self.handle.index.update_episode(eid, recording=path)
        r.episode_id = eid
        return Trip(eid, r, arrival, recording=path)

    def try_go(self, goal_image, **kw) -> Trip:
        """As `go`, but a goal that cannot be localized is a failed trip, not an error."""
        try:
            return self.go(goal_image, **kw)
        except GoalNotLocalized as e:
            self.robot.stop()
            return Trip(None, None, None, error=str(e))
