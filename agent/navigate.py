"""Reaching a goal image (paper Alg. 2): localize, Dijkstra, waypoint, relative pose, PD.

Every control step:
1. embed o_t once (late fusion) and localize it by its most-traversable neighbours: the
   nodes around the last localized one first (a temporal prior), all nodes' nearest
   neighbours in embedding space when nothing nearby matches (the global fallback);
2. plan with Dijkstra over the graph plus o_t and o_G, joined to the graph by edges to
   their most-traversable nodes. The graph and the goal do not change within an episode,
   so the distances from every node to o_G are one Dijkstra (networkx, on the reversed
   graph) when the goal is set; a step then minimises T(o_t, n) + dist(n, o_G) over o_t's
   edges, which is exactly the shortest path from o_t, replanned every step;
3. the next waypoint o_w on that path gives P(o_t, o_w), the waypoint's pose in the
   robot's frame, which a PD controller on odometry drives towards.
The goal counts as reached when T(o_t, o_G) stays below a threshold for a few steps.

Beyond the paper, with `nav.geometry` (agent/geometry.py): the waypoint's bearing comes
from the images' matched features (by default the visual compass); o_G, and o_t at every
global localization, go to whichever of T's best matches those features verify
(`nav.verify`; with `nav.unmatched: verified`, also where nothing around o_t's node
matches well); mid-trip o_t moves elsewhere only where they verify it
(`nav.relocalize_matches`; a trip that started unverified looks again a few steps,
`nav.recheck_start`); along a graph's `turn` edge (`graph.turn_radius`) the robot
turns on the spot; it turns in place to find a waypoint whose features no longer match
(`nav.search_turn`); the waypoint is never a node already passed (`nav.skip_passed`); T's
"reached" needs some of the goal image's features, and those features seen again also
count towards reached (`nav.reach_matches`, `nav.reach_plan`); with `nav.odometry_edges`
(off), a waypoint that the route reaches along one episode's edges is placed by that
episode's odometry from the route's first node (teach and repeat); with
`nav.reverse_speed` (off), a plan that goes back along one episode backs up along it, by
that episode's odometry, the recorded views still ahead of the camera. A bump
(`penalize`) or a stall (`stalled`, `nav.stall_s`) makes the way the robot was on dearer
for the rest of the trip. With
`nav.localization: filter`, a belief over the nodes (agent/localize.py) replaces the
temporal prior.
"""

from __future__ import annotations

import itertools
import math
import os
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import torch

from agent.config import NavConfig
from agent.geometry import blend
from agent.localize import GraphFilter
from learner.pairs import wrap
from memory.graph import chain_of

GOAL = "goal"
PLACE_OUT_M = 1.5  # `nav.place_exit`: m from the spot at which the way out is left to the plan
PLACE_OUT_STEPS = 40  # ... or after this many control steps (8 s at 5 Hz) past the turn
TURN_SEEN = 0.3  # rad: `nav.turn_seen`'s far node faced within this, by the compass
PLACE_FACED = 0.15  # rad: turned to the way out
REVERSE_LEAD = 1.5  # m: backing up, the target is this far back along the episode (or its end)
FIX_STEPS = 40  # `nav.anchor_unmatched: odometry`: a match is carried this many steps at most
FIX_M = 4.0  # ... and this many metres (wheel odometry drifts with distance)
GATE_HOPS = 30  # `nav.motion_gate`: edges along an episode (about a metre each) it reaches
LEG_END = 0.75  # m: `nav.back_leg`: the stretch is driven when its last node is this near ...
LEG_SLACK = 3.0  # ... or after this many times its length's steps at full speed ...
LEG_TURN = 30  # ... plus these (turning round first)
LEG_MATCHES = 30  # ... committed to only where its first node's frame shares this many features
LEG_GOAL = 20.0  # steps: ... and ends at its first node the plan puts this near the goal
LEG_HOPS = 6  # `nav.back_links`: edges along one episode searched for a link's odometry
DIRECT = "o_t"  # penalize()'s answer for a bump on the way straight at the goal


class GoalNotLocalized(Exception):
    """No remembered observation is near enough to the goal image."""


@dataclass
class StepInfo:
    linear: float
    angular: float
    localized: int  # graph node o_t was localized to
    scope: str  # how: "local" (around the last localization) or "global"; "leg": by odometry
    # on a stretch back along an episode (`nav.back_leg`), o_t its nearest node
    waypoint: int | str  # next node on the path (or GOAL)
    path: list  # nodes from the waypoint to the goal
    pose: np.ndarray  # P(o_t, o_w): waypoint in the robot frame (dx, dy, dtheta)
    to_goal: float  # T(o_t, o_G), steps
    plan_cost: float  # T(o_t, o_w) + dist(o_w, o_G), steps
    reached: bool = False
    timings: dict = field(default_factory=dict)
    inliers: int = 0  # two-view matches behind the bearing (0: P's own)
    route: list = field(default_factory=list)  # planned nodes from o_t's first one to the waypoint
    goal_matches: int = 0  # agreeing features between o_t and the goal image (with geometry)


class WaypointController:
    """PD on heading towards a waypoint held in the odometry frame, speed by distance."""

    def __init__(self, config: NavConfig, max_linear: float, max_angular: float, rate_hz: float):
        self.c, self.vmax, self.wmax, self.dt = config, max_linear, max_angular, 1.0 / rate_hz
        self.reset()

    def reset(self) -> None:
        self.target = None
        self.prev_alpha = 0.0
        self.held = 0  # `face_hold`: steps the target has been kept while turning to it

    def command(self, odometry: np.ndarray, rel: np.ndarray) -> tuple[float, float]:
        x, y, th = odometry
        c, s = math.cos(th), math.sin(th)
        new = np.array([x + c * rel[0] - s * rel[1], y + s * rel[0] + c * rel[1]])
        # `nav.face_hold` (beyond the paper): turning to face the target, the view sweeps
        # through other nodes and the plan's waypoint with it; the target turned to stays
        full = math.ceil(2 * math.pi / (self.wmax * self.dt))  # a full turn's steps
        hold = self.c.face_hold > 0 and self.target is not None and self.held < full
        if hold and abs(self.prev_alpha) > self.c.face_hold:
            self.held += 1
        elif self.target is None or np.hypot(*(new - self.target)) > 2.0:
            self.target, self.held = new, 0  # a new waypoint: jump to it
        else:
            self.target = self.c.smoothing * self.target + (1 - self.c.smoothing) * new
            self.held = 0
        dx, dy = self.target[0] - x, self.target[1] - y
        rho = math.hypot(dx, dy)
        alpha = math.remainder(math.atan2(dy, dx) - th, 2 * math.pi)
        if math.hypot(rel[0], rel[1]) < self.c.face_near and len(rel) > 2:
            # `nav.face_near` (beyond the paper): the waypoint stands where the robot does
            # (a turn edge's far node, placed by its episode's odometry), so its bearing is
            # noise: face the way its frame was taken, on the spot. On the diagnosis the
            # robot otherwise stood still at a spin, its target at its feet, until a stall
            # (0.6% of the town's steps). At 0.3 m: 19 goals of 85 against 22. Off
            alpha = math.remainder(float(rel[2]), 2 * math.pi)
            self.target, rho = None, 0.0
        w = self.c.kp * alpha + self.c.kd * (alpha - self.prev_alpha) / self.dt
        self.prev_alpha = alpha
        v = min(self.vmax, self.c.k_linear * rho) * max(0.0, math.cos(alpha)) ** 2
        return float(v), float(np.clip(w, -self.wmax, self.wmax))


class Navigator:
    """ViNG's deployment loop on one graph. `set_goal()` once, then `step()` per image."""

    def __init__(
        self,
        model,
        graph: nx.DiGraph,
        embeddings: np.ndarray,
        config: NavConfig,
        controller: WaypointController,
        geometry=None,
        node_features=None,
    ):
        """`geometry` (agent.geometry.TwoView) and `node_features` (node -> the ORB features
        of its recorded frame, agent.geometry.NodeFeatures) put the two-view bearing into P's
        relative pose where enough features match (`nav.geometry`); without them the pose is
        P's alone, as in the paper."""
        if model.config.fusion != "late":
            raise ValueError("navigation needs a late-fusion model (graph nodes are embeddings)")
        self.model, self.g, self.c, self.ctl = model, graph, config, controller
        self.emb = torch.as_tensor(embeddings)
        self.n = len(embeddings)
        self.unit = self.emb / (self.emb.norm(dim=1, keepdim=True) + 1e-8)
        self.head_t, self.head_p = model.traversability_head, model.pose_head
        self.bins = model.bin_values
        # each node's projection for "from node" and "to node" pairs, computed once
        with torch.no_grad():
            self.from_nodes = self.head_t.from_i(self.emb)
            self.to_nodes = self.head_t.from_j(self.emb)
        self.rev = graph.reverse(copy=False)
        self.geo, self.node_features = geometry, node_features
        # (u, v) -> steps added after bumps, this navigator's own: the graph may be shared
        # (ving eval's trials, a practice session's trips) and one trip's bumps are its own
        self.penalties: dict[tuple, float] = {}
        # edges between two episodes' nodes (one drive's episodes are one: `chain_of`),
        # dearer by `nav.across_steps` in every plan
        self.across = (
            {(u, v) for u, v in graph.edges if chain_of(graph.nodes[u]) != chain_of(graph.nodes[v])}
            if config.across_steps > 0
            else set()
        )
        self.direct_penalty = 0.0  # steps added to going straight at the goal, after bumps
        self._unmatched, self._search_sign = 0, 1.0  # steps without the waypoint's features
        self._turn_edge, self._turned = None, 0.0  # a turn on the spot under way (rad so far)
        self._spun, self._spun_at = 0.0, None  # rad turned in place, and where (odometry) last
        self._turn_sign, self._turn_done = 0.0, 0.0  # a turn on the spot's way, rad so far
        self._spin_sign = 0.0  # the way the last command turned on the spot (0: it drove)
        self._turn_signed = 0.0  # with `turn_hold`: the turn under way, signed (rad)
        self._reversed = False  # the last step backed up (`nav.reverse_speed`)
        self._fix = None  # `anchor_unmatched: odometry`: (node, its pose, odometry, age)
        self._leg = None  # `nav.back_leg`: the stretch back along an episode under way
        self.goal_feat = None
        self.goal_emb = None
        self.dist = None
        self.last = None
        self.lost = 0  # consecutive steps without a good local match
        self._rechecks = 0  # steps left to recheck an unverified first localization
        self._pending = None  # with `relocalize_agree`: (node, searches agreeing so far)
        self._matched = None  # with `unmatched: driven`: (node, odometry x, y) of the last match
        self._trail: deque = deque(maxlen=config.relocalize_after + 1)  # recent odometry x, y
        # with `follow_route`: the last step's plan, and the nodes o_t stood on lately
        self._route: list = []
        self._passed: deque = deque(maxlen=3)
        # `motion_gate`: the last anchor (a node the view matched well, the odometry then),
        # the odometry this step, and each node's poses along its episode (computed once)
        self._gate, self._odo, self._gate_poses = None, None, {}
        self._scale = None  # `nav.start_odometry`: the graph's steps per metre and half turn
        # recent (embedding, features) of the robot's views, for `relocalize_trail`
        self._views: deque = deque(maxlen=max(config.relocalize_trail, 0) + 1)
        self.verified = 0  # agreeing features of verify()'s last pick
        self._rels, self._rels_here = {}, None  # _rel's matches with the current view
        self._side = None  # (pid, the worker thread that runs ORB on the view)
        self.filter = (
            GraphFilter(graph, self.n, config.filter_move, config.filter_floor)
            if config.localization == "filter"
            else None
        )

    def _worker(self) -> ThreadPoolExecutor:
        """One worker thread beside the control step: OpenCV's ORB on the view runs there
        while torch embeds it (both release the GIL, so the two use both cores). Made on
        first use, and again in a forked child, where the parent's thread does not run; it
        ends with the navigator."""
        if self._side is None or self._side[0] != os.getpid():
            self._side = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix="ving-features"))
        return self._side[1]

    def _node_features(self, node: int):
        return self.node_features(node) if self.node_features is not None else None

    def _rel(self, here, node: int):
        """`geo.relative(here, node's features)`, matched once per view: a step asks about
        the same nodes in several places (T's best matches verified, o_t's node, the
        route's first node), and one match of 400 ORB features costs about 0.8 ms
        (`geometry.cross_matches`, one thread)."""
        if here is not self._rels_here:
            self._rels, self._rels_here = {}, here
        if node not in self._rels:
            there = self._node_features(int(node))
            rel = self.geo.relative(here, there) if here is not None and there is not None else None
            self._rels[node] = rel
        return self._rels[node]

    def _may_match(self, here, node: int) -> bool:
        """Whether `_rel(here, node)` fits `nav.match_budget`: the node is matched with this
        view already, or the view has had fewer matches than that."""
        if self.c.match_budget <= 0 or here is not self._rels_here:
            return True
        return node in self._rels or len(self._rels) < self.c.match_budget

    # T and P against nodes -------------------------------------------------------------
    @torch.no_grad()
    def _t_probs_to_nodes(self, e: torch.Tensor, nodes: np.ndarray) -> torch.Tensor:
        """T's distribution over distance bins from one observation embedding e to nodes n."""
        h = self.head_t.from_i(e[None]) + self.to_nodes[torch.as_tensor(nodes)]
        return torch.softmax(self.head_t.rest(h), -1)

    def _t_to_nodes(self, e: torch.Tensor, nodes: np.ndarray) -> np.ndarray:
        """T(o, n), the expected distance, for one observation embedding e and many nodes n."""
        return (self._t_probs_to_nodes(e, nodes) @ self.bins).numpy()

    @torch.no_grad()
    def _t_from_nodes(self, e: torch.Tensor, nodes: np.ndarray) -> np.ndarray:
        """T(n, o) for many nodes n and one observation embedding e."""
        h = self.from_nodes[torch.as_tensor(nodes)] + self.head_t.from_j(e[None])
        return (torch.softmax(self.head_t.rest(h), -1) @ self.bins).numpy()

    @torch.no_grad()
    def _t_to_goal(self, e: torch.Tensor) -> float:
        return float((torch.softmax(self.head_t(e[None], self.goal_emb[None]), -1) @ self.bins)[0])

    @torch.no_grad()
    def _nearest(self, e: torch.Tensor, k: int) -> np.ndarray:
        sim = self.unit @ (e / (e.norm() + 1e-8))
        k = min(k, self.n)
        return torch.topk(sim, k).indices.numpy()

    @torch.no_grad()
    def _cosine(self, e: torch.Tensor, nodes: np.ndarray) -> np.ndarray:
        """The cosine between the embedding e and the nodes' (the order `_nearest` ranks)."""
        return (self.unit[torch.as_tensor(nodes)] @ (e / (e.norm() + 1e-8))).numpy()

    @torch.no_grad()
    def embed(self, image: np.ndarray) -> torch.Tensor:
        if self.model.training:  # eval() walks every module: 0.5 ms a step, so only when needed
            self.model.eval()
        return self.model.embed(self.model.fit(image[None]))[0]

    # goal --------------------------------------------------------------------------------
    def set_goal(self, goal_image: np.ndarray | None = None, node: int | None = None) -> dict:
        """Join o_G to the graph and compute every node's distance to it."""
        if node is not None:
            if not 0 <= node < self.n:
                raise GoalNotLocalized(f"node {node} is not in the graph (0..{self.n - 1})")
            self.goal_emb = self.emb[node]
            self.goal_feat = self._node_features(node) if self.geo is not None else None
        else:
            self.goal_emb = self.embed(goal_image)
            self.goal_feat = self.geo.features(goal_image) if self.geo is not None else None
        cand = self._nearest(self.goal_emb, max(self.c.candidates, self.c.connect))
        d = self._t_from_nodes(self.goal_emb, cand)
        order = np.argsort(d)[: self.c.connect]
        # the best match: T's, or the one of T's best whose frame the goal image's features
        # match (verified); then the most-traversable nodes as good as it, within a margin
        # (a node that only just passes the cutoff is more often a look-alike than the place)
        first = (
            self.verify(self.goal_feat, cand, d, self.c.goal_cutoff, e=self.goal_emb)
            if node is None
            else None
        )
        first = int(order[0]) if first is None else first
        limit = min(self.c.goal_cutoff, float(d[first]) + self.c.join_margin)
        joined = [(int(cand[k]), float(d[k])) for k in [first, *order] if d[k] < limit]
        seen = self._goal_seen(cand) if node is None else []
        # the place the features show first, each as near as "reached" or T's
        reach = self.c.reach_threshold
        joined = [(int(cand[k]), min(float(d[k]), reach)) for k in seen[: self.c.connect]] + joined
        merged: dict[int, float] = {}  # each node once, where it first comes, at its least
        for n, x in joined:
            merged[n] = min(x, merged.get(n, x))
        joined = self._one_place(list(merged.items()))
        if node is not None:
            joined = [(node, 0.0)] + [j for j in joined if j[0] != node]
        if not joined:
            raise GoalNotLocalized(
                f"the goal image matches no remembered place (nearest is {d.min():.1f} steps away, cutoff {self.c.goal_cutoff:g})"
            )
        self._joined = dict(joined)
        self.penalties = {}  # a new trip: the last one's bumps were its own
        self.direct_penalty = 0.0
        self._unmatched, self._turn_edge = 0, None
        self._spun, self._spun_at = 0.0, None
        self._turn_sign, self._turn_done = 0.0, 0.0
        self._spin_sign, self._turn_signed = 0.0, 0.0
        self._exit, self._left = None, None  # `nav.place_exit`: the way out, the spot left
        self._leg = None
        self._plan()
        self.paths_from = None
        self.forget()
        self.ctl.reset()
        return {"joined": joined, "reachable_nodes": len(self.dist) - 1}

    def _goal_seen(self, cand: np.ndarray) -> list[int]:
        """`nav.goal_matches` (beyond the paper): the candidates whose frames share at least
        that many agreeing features with the goal image (indices into `cand`, as
        `verify` answers), most first. Matched outside
        `match_budget` (once a trip, about 1 ms a candidate). On the park's diagnosis draws T
        put the nodes at 6 of 40 goal photos (within 2 m, facing its way) 40-50 steps
        from them, d_max being 50, and no node under `goal_cutoff` (the photos taken at
        another hour than the outing that recorded those nodes), while 45-127 features
        agreed; the look-alikes T joined instead shared 0-22."""
        f = self.goal_feat
        if self.geo is None or f is None or self.c.goal_matches <= 0:
            return []
        hits = []
        for k, n in enumerate(cand.tolist()):  # `_rel`: what `verify` matched is not again
            rel = self._rel(f, int(n))
            if rel is not None and rel.inliers >= self.c.goal_matches:
                hits.append((-rel.inliers, int(n), k))
        return [k for *_, k in sorted(hits)]

    @property
    def tentative(self) -> bool:
        """o_t's first localization was not verified, and it is still being rechecked."""
        return self._rechecks > 0

    @property
    def goal_verifiable(self) -> bool:
        """The goal image has features enough for its matches to confirm T's "reached"."""
        f = self.goal_feat
        return (
            self.geo is not None and f is not None and len(f.points) >= self.c.geometry_min_inliers
        )

    def _one_place(self, joined: list) -> list:
        """Keep the matches that the graph puts within `join_radius` steps of the best one,
        either way: one image is one place, and a match far from the best along the graph
        is a look-alike somewhere else, which would draw the plan there."""
        if len(joined) < 2 or joined[0][0] not in self.g:
            return joined
        near = both_ways(self.g, self.rev, joined[0][0], self.c.join_radius)
        return [j for j in joined if j[0] in near]

    def _plan(self) -> None:
        """Every node's distance to o_G: one Dijkstra from the goal on the reversed graph."""
        h = self.g.reverse(copy=True)
        for (u, v), p in self.penalties.items():
            if h.has_edge(v, u):  # (practice may have removed a failed edge since)
                h[v][u]["weight"] = float(h[v][u]["weight"]) + p
        for u, v in self.across:
            if h.has_edge(v, u):
                h[v][u]["weight"] = float(h[v][u]["weight"]) + self.c.across_steps
        h.add_node(GOAL)
        for n, w in self._joined.items():
            h.add_edge(GOAL, n, weight=w)
        self.dist = nx.single_source_dijkstra_path_length(h, GOAL, weight="weight")

    def penalize(self, info: StepInfo, penalty: float) -> tuple | None:
        """The robot bumped into something on its way along an edge: that edge costs
        `penalty` steps more from now on, and the plan is redone around it."""
        edge = bumped_edge(self.g, info)
        if penalty > 0 and edge is None and info.waypoint == GOAL and not info.route:
            # straight at the goal, off the graph (beyond the paper): that way is dearer too,
            # or P points the same way from the same view and the same push follows
            self.direct_penalty += penalty
            return (DIRECT, GOAL)
        if penalty <= 0 or edge is None:
            return None
        self.penalties[edge] = self.penalties.get(edge, 0.0) + penalty
        self._leg = None  # a stretch driven back that bumps is planned again
        self._plan()
        return edge

    def stalled(self, aimed: dict, penalty: float) -> list:
        """The plan's cost has not come down for `nav.stall_s` (beyond the paper). `aimed`
        counts the steps each waypoint was aimed at since it last did; those aimed at for
        at least a fifth of them cost `penalty` steps more to reach (every edge into them;
        the goal itself: going straight at it), and o_t is localized afresh. The plan
        otherwise sends the robot again and again over a link it cannot drive (a
        look-alike merged into a node, a shortcut T or the features wrongly accepted), or
        from a node o_t stays localized to while the robot drifts away from it. Returns
        the nodes made dearer."""
        total = sum(aimed.values())
        hit = [w for w, k in aimed.items() if k * 5 >= total] if penalty > 0 else []
        for w in hit:
            if w == GOAL:
                self.direct_penalty += penalty
                continue
            for u in self.g.predecessors(w):
                self.penalties[(u, w)] = self.penalties.get((u, w), 0.0) + penalty
            if w in self._joined:  # and o_G's edge from it
                self._joined[w] += penalty
        self._plan()
        self.forget()
        self.ctl.reset()
        return hit

    def weight(self, u: int, v: int) -> float:
        """The edge's steps in this navigator's plan: T's, plus any bump penalty, plus
        `nav.across_steps` between two episodes."""
        across = self.c.across_steps if (u, v) in self.across else 0.0
        return float(self.g[u][v]["weight"]) + self.penalties.get((u, v), 0.0) + across

    def path_from(self, node: int, limit: int = 200) -> list:
        """Nodes from `node` to the goal, following decreasing distance."""
        path = [node]
        while path[-1] != GOAL and len(path) < limit:
            n = path[-1]
            if n in self._joined and self._joined[n] + 1e-9 >= self.dist[n]:
                path.append(GOAL)
                break
            nxt = min(
                self.g.successors(n),
                key=lambda m: self.weight(n, m) + self.dist.get(m, math.inf),
                default=None,
            )
            if nxt is None or nxt not in self.dist:
                break
            path.append(nxt)
        return path

    def _searching(self, waypoint, geo, there) -> bool:
        """Turn in place to find the waypoint's view (beyond the paper, with geometry): when
        no feature of the waypoint's recorded frame has matched for `nav.search_after`
        steps, the waypoint is mostly beside or behind the robot, and P, trained on views
        ahead, says "ahead" anyway (on the diagnosis: true bearing median 120 deg, P's error
        115 deg, its side a coin flip). A full turn at most (then P for as long), towards
        the side the features last put the waypoint."""
        if self.c.search_turn <= 0 or there is None or waypoint == GOAL:
            self._unmatched = 0
            return False
        if geo is not None:
            self._unmatched = 0
            self._search_sign = 1.0 if geo.bearing >= 0 else -1.0
            return False
        self._unmatched += 1
        turn = int(math.ceil(2 * math.pi / (self.c.search_turn * self.ctl.dt)))
        k = self._unmatched - self.c.search_after
        return k > 0 and (k - 1) % (2 * turn) < turn

    def _turning(self, ahead: list) -> float | None:
        """The plan's first edge from o_t's node is a turn on the spot (a `turn` edge of
        the graph, from the episodes' odometry): the angular speed to turn at, that way, for
        as far as the odometry turned there (and half a radian more); None otherwise. Once
        the view matches the nodes beyond, o_t is localized there and the plan goes on from
        them. (The waypoint may be o_t's node itself, or a node beyond the turn, whose view
        P, trained on views ahead, would call ahead.)"""
        edge = self.g.get_edge_data(*ahead[:2]) if len(ahead) > 1 else None
        if not edge or edge.get("kind") != "turn" or self.c.search_turn <= 0:
            return None
        turn = float(edge["turn"])
        if self.c.turn_hold > 0:
            # `nav.turn_hold`: the turn is to the far node; o_t's node changing as the
            # view turns (the members of one place, each turned its own way from the far
            # one) does not start it again, and near a half turn it goes the way it turns
            key = ahead[1]
            if key != self._turn_edge:
                self._turn_edge, self._turned = key, 0.0
                self._turn_signed = self._held(turn)
            turn = self._turn_signed
        else:
            key = tuple(ahead[:2])
            if key != self._turn_edge:  # a new turn (the same one planned again goes on)
                self._turn_edge, self._turned = key, 0.0
        if self._turned >= abs(turn) + 0.5:
            return None  # turned as far as the episode did, and not relocalized: P's way
        rate = min(self.c.search_turn, self.ctl.wmax)
        self._turned += rate * self.ctl.dt
        return math.copysign(rate, turn)

    def _turned_to(self, path: list, here) -> list:
        """`nav.turn_seen` (beyond the paper, with geometry): the plan starting with a turn
        on the spot (a turn edge) whose far node's frame the view already matches, by that
        many agreeing features and facing it within `TURN_SEEN` rad by the compass, starts
        from that node instead: the turn is done. At the exploration's spins the view
        turns the robot's node round the spin's nodes, each with its own turn to the way
        out, and on the diagnosis a third of the steps planned a turn first, making no
        way (the robot turned round and round at the spin, facing the way out on the way).
        At 25 it reached 42 goals of 160 trials against 41, and the plans starting with a
        turn were hardly fewer (benchmarks/NAVIGATION.md). Off."""
        if self.c.turn_seen <= 0 or here is None or self.geo is None or len(path) < 3:
            return path
        edge = self.g.get_edge_data(path[0], path[1], default={})
        if edge.get("kind") != "turn" or path[1] == GOAL:
            return path
        rel = self._rel(here, path[1])
        if rel is None or rel.inliers < self.c.turn_seen or abs(rel.turn) > TURN_SEEN:
            return path
        return path[1:]

    def _crossed_to(self, path: list, here) -> list:
        """`nav.cross_seen` (beyond the paper, with geometry and `nav.odometry_edges`): the
        plan starting with an edge across episodes (no odometry: a verified link, a
        shortcut) whose far node's frame the view matches by that many agreeing features
        starts from that node, for up to `lookahead` such edges in a row. The robot is at
        that node's place as well, and the waypoint is then placed along its episode's
        odometry from it (`_driven`, `_carrot`). Otherwise nothing places it but P and the
        features of the waypoint itself: where the plan's first edge was across episodes,
        the waypoint was truly behind the robot on 27-45% of the steps on the town's
        traces (39% where it was the plan's first node itself, 1.1 m off), P and the
        compass saying so on 1-2% (benchmarks/NAVIGATION.md). At 10 it did away with most
        of those steps and completed more of the path, but reached 86 goals of 270
        diagnosis trials against 84 and 4 of `ving eval`'s 15 against 8. Off."""
        if self.c.cross_seen <= 0 or not self.c.odometry_edges or here is None or self.geo is None:
            return path
        for _ in range(self.c.lookahead):
            if len(path) < 2 or path[1] == GOAL:
                break
            if self.g.get_edge_data(path[0], path[1], default={}).get("rel") is not None:
                break
            rel = self._rel(here, path[1])
            if rel is None or rel.inliers < self.c.cross_seen:
                break
            path = path[1:]
        return path

    def _held(self, turn: float) -> float:
        """`turn` (rad, signed), or the same heading reached the other way round where it
        is more than `nav.turn_hold` and the robot already turns on the spot that other
        way. Beyond the paper: at a place an episode turned round at, one node's turn to
        the node facing back is +3.0 rad and its neighbour's -3.1 (on the diagnosis, a
        trip turned to and fro there for 500 steps, its o_t 0.5-2 m from the truth)."""
        if (
            self.c.turn_hold <= 0
            or self._spin_sign == 0.0
            or abs(turn) <= self.c.turn_hold
            or math.copysign(1.0, turn) == self._spin_sign
        ):
            return turn
        return turn - math.copysign(2 * math.pi, turn)

    def _driven(self, route: list) -> np.ndarray | None:
        """The waypoint's pose in the frame of the route's first node, as the episode that
        recorded them drove it (the edges' odometry `rel`), or None where an edge of the
        route has none (across episodes, or a graph built before edges carried it)."""
        if len(route) < 2:
            return None
        pose = np.zeros(3)
        for u, v in itertools.pairwise(route):
            rel = self.g.get_edge_data(u, v, default={}).get("rel")
            if rel is None:
                return None
            pose = compose(pose, np.asarray(rel, float))
        return pose

    def _lead(self, node: int | None, first: int, hops: int = 4) -> np.ndarray | None:
        """`nav.odometry_anchor: localized`: the route's first node's pose in the frame of
        o_t's node `node`, by the odometry of the one episode whose edges join them within
        `hops` (either way along it), or None. o_t joins the graph by its most-traversable
        nodes, which T puts a few steps ahead, and the plan starts from whichever is
        cheapest to the goal: with o_t's node given by the sim's truth in the park (a
        practice site missing 124 nodes, see benchmarks/NAVIGATION.md), the route's first node was 2.6 m
        from the robot (median), 34 deg turned, and standing it where the robot is put the
        waypoint's bearing 45 deg off (median)."""
        if node is None:
            return None
        if node == first:
            return np.zeros(3)
        return self._offsets(node, hops).get(first)

    def _offsets(self, node: int, hops: int, back: bool = False) -> dict:
        """The nodes within `hops` of `node` along its episode's edges with odometry
        (`_one_episode`; `back`: against them), each with its pose in `node`'s frame by
        that odometry."""
        seen = {node: np.zeros(3)}
        for u, v in nx.bfs_edges(self._one_episode(), node, depth_limit=hops, reverse=back):
            rel = np.asarray(self.g.edges[(v, u) if back else (u, v)]["rel"], float)
            seen[v] = compose(seen[u], invert(rel) if back else rel)
        return seen

    def _one_episode(self) -> nx.DiGraph:
        """A view of the graph's edges along one episode and its turns: those carry that
        episode's odometry (`rel`); merges and shortcuts, across episodes, do not."""
        g = self.g
        return nx.subgraph_view(g, filter_edge=lambda u, v: g.edges[u, v].get("rel") is not None)

    def _carrot(self, path: list, k: int) -> int:
        """`nav.carrot_m` (beyond the paper, with `nav.odometry_edges`): the waypoint pushed
        on along the plan (within `nav.lookahead` nodes) while one episode's odometry goes on
        from the route's first node, to the first node at least `carrot_m` from it by that
        odometry (or the last the odometry reaches): pure pursuit's carrot, no further than
        where that odometry has turned `carrot_turn` rad from the route's first node (a
        carrot beyond a corner pulls the robot across it). The route's first node stands
        where the robot is, a metre or so off, and a waypoint 1-2 m away (T's
        `waypoint_min`) is then often truly beside or behind the robot; from further on the
        same error turns the bearing less."""
        pose, j = np.zeros(3), 0
        for u, v in itertools.pairwise(path[: self.c.lookahead + 1]):
            rel = None if v == GOAL else self.g.get_edge_data(u, v, default={}).get("rel")
            if rel is None:
                break
            pose, j = compose(pose, np.asarray(rel, float)), j + 1
            far = math.hypot(pose[0], pose[1]) >= self.c.carrot_m
            if j >= k and (far or abs(pose[2]) > self.c.carrot_turn):
                return j
        return max(k, j)

    def _anchor(self, e: torch.Tensor, node: int, geo) -> np.ndarray:
        """The route's first node's pose in the robot's frame, for `nav.odometry_edges`.
        `nav.odometry_anchor: robot`: where the robot stands (o_t is localized there),
        facing as the features' turn says. `p`: at P's distance, the features' way. The
        compass reads the turn between the views (2 deg median error on the diagnosis),
        not the bearing of the node's position: as a bearing it was off by about as much
        as the node truly lay to the side (median 151 deg for nodes behind the robot), so
        `p` placed the node, and the route after it, off to the side."""
        if self.c.odometry_anchor != "p":
            return np.array([0.0, 0.0, geo.turn])
        return blend(self.head_p(e[None], self.emb[node][None])[0].numpy(), geo)

    def _p_anchor(self, e: torch.Tensor, node: int) -> np.ndarray:
        """`nav.anchor_unmatched`: the route's first node's pose in the robot's frame where
        its frame matches no feature, by P alone: P's pose with `odometry_anchor: p`, else
        the node standing at the robot, turned as P says. The route's first node is o_t's
        node or a few steps from it, a pair like those P was trained on; the waypoint past
        it may lie behind the robot (a route back along an episode), where P, asked about
        it, says ahead (on the town's traces: 1 m ahead where it was 2.6 m behind)."""
        p = self.head_p(e[None], self.emb[node][None])[0].numpy()
        return p if self.c.odometry_anchor == "p" else np.array([0.0, 0.0, float(p[2])])

    def _carried(self, node: int) -> np.ndarray | None:
        """`nav.anchor_unmatched: odometry`: `node`'s pose in the robot's frame from the
        last node whose frame matched (`_fix`: that node, its pose in the robot's frame
        then, the odometry then), carried by the robot's odometry since, and `node`'s pose
        from it along its episode; None when that match is more than `FIX_STEPS` steps or
        `FIX_M` metres old, or `node` is not on its episode nearby. The robot that has
        turned on the spot to go back along a street driven one way faces where no
        recorded view looks; its wheels still know where the views it last matched were."""
        if self._fix is None:
            return None
        at, start, odo, age = self._fix
        if age > FIX_STEPS or np.hypot(*(self._odo[:2] - odo[:2])) > FIX_M:
            return None
        rel = self._episode_poses(at).get(node)
        if rel is None:
            return None
        return compose(compose(compose(invert(self._odo), odo), start), rel)

    def _may_spin(self, xy: np.ndarray) -> bool:
        """Whether the robot may turn in place this step: at most `spin_max` rad of it
        until the odometry has moved `spin_reset` m from where it last did. A turn edge
        turns the view to another node's, whose plan may start with a turn back (two nodes
        of one street, each localized a few metres off): on the diagnosis two trips turned
        to and fro on the spot for 150 steps until they were called stuck."""
        if self.c.spin_max <= 0:
            return True
        if self._spun_at is not None and np.hypot(*(xy - self._spun_at)) >= self.c.spin_reset:
            self._spun = 0.0
        return self._spun < self.c.spin_max

    def _place_way(self, odometry: np.ndarray) -> dict | None:
        """`nav.place_exit` (beyond the paper): the way out of the place o_t's node stands
        at, once chosen there. A place is o_t's node and the nodes its turn edges join it
        to (one spot, seen other ways). Its way out is the node p of it and the edge from p
        to a node q outside it (q ahead of p by their episode's odometry, where the edge
        has it) that are cheapest to the goal, the turn from o_t's node to p included;
        the robot turns to p's heading by odometry (`phase` turn), then drives the route
        from p, q (`phase` out) until 1.5 m from the spot or 8 s, and does not choose at
        that spot again until it has left it. At the exploration's spins (a spot seen
        every way) o_t goes round the spin's nodes as the view turns, and each step's plan
        with it: on the shipped diagnosis half the trips' steps fell in 10 s or more
        within 1 m of one spot (benchmarks/NAVIGATION.md, "At one spot")."""
        xy = np.asarray(odometry[:2], float)
        ex = self._exit
        if ex is not None:
            ex["steps"] += 1
            gone = np.hypot(*(xy - ex["at"])) > PLACE_OUT_M
            if gone or ex["steps"] > ex["limit"]:
                self._exit, self._left = None, ex["at"]
                return None
            return ex
        if self._left is not None and np.hypot(*(xy - self._left)) < PLACE_OUT_M:
            return None
        n = self.last
        if n is None or n not in self.g:
            return None
        place = {n: 0.0} | {
            m: float(k["weight"]) for m, k in self.g[n].items() if k.get("kind") == "turn"
        }
        if len(place) < 2:
            return None
        best = None
        for p, turn_w in place.items():
            for q, k in self.g[p].items():
                if q in place or k.get("kind") == "turn" or q not in self.dist:
                    continue
                rel = k.get("rel")
                if rel is not None and rel[0] < 0.3:
                    continue  # not ahead of p the way its episode drove
                c = turn_w + float(k["weight"]) + self.dist[q]
                if best is None or c < best[0]:
                    best = (c, p, q)
        if best is None:
            return None
        _, p, q = best
        turn = 0.0 if p == n else float(self.g[n][p].get("turn", 0.0))
        rate = min(self.c.search_turn, self.ctl.wmax) if self.c.search_turn > 0 else 1.0
        self._exit = {
            "node": p,
            "next": q,
            "heading": float(odometry[2]) + turn,
            "at": xy,
            "steps": 0,
            "limit": math.ceil(abs(turn) / (rate * self.ctl.dt)) + PLACE_OUT_STEPS,
            "rate": rate,
        }
        return self._exit

    def _committed(self, v: float, w: float) -> float:
        """A turn on the spot goes on the way it started (`nav.turn_commit`, beyond the
        paper), for up to a full turn: the view changes as the robot turns, o_t with it, and
        the new node's plan may want the other way. On the diagnosis, with o_t, the graph's
        links, the goal's join and the waypoint's pose all from the sim's truth, 76% of the
        steps were turns on the spot, and 1148 of them turned the other way from the step
        before (4 with this; the shipped navigator: 19%, and 61). On a graph from
        exploration that turns only at corners it reached fewer goals; with
        `collect.spin_every`'s turn edges (a spot seen every way), which without it
        reversed the robot's turns on the spot twice as often, it reached as many and
        completed more than twice the path (benchmarks/NAVIGATION.md): on since."""
        if not self.c.turn_commit or v > 0.1 * self.ctl.vmax or abs(w) < 0.3:
            self._turn_sign, self._turn_done = 0.0, 0.0
            return w
        if self._turn_sign == 0.0 or self._turn_done >= 2 * math.pi:
            self._turn_sign, self._turn_done = math.copysign(1.0, w), 0.0
        self._turn_done += abs(w) * self.ctl.dt
        return math.copysign(abs(w), self._turn_sign)

    def _backwards(self, path: list) -> int:
        """Beyond the paper (`nav.reverse_speed`): where the plan's first edges go back
        along one episode (the far end behind the near one by that episode's odometry),
        the index on `path` of the node to reverse to: the first at least `REVERSE_LEAD`
        m back by that odometry, or the last before the plan turns away. 0: drive forward.
        T was never trained on going back in time (those pairs have no label) and puts
        such a link a little cheaper than the way forward (on the urban dev graph, 71% of
        1459 pairs), so plans use them; but turning round to follow one faces the robot
        the way no episode looked, where P and the compass have nothing to go on, and the
        robot leaves the graph. Backing up keeps the recorded view ahead of the camera."""
        if self.c.reverse_speed <= 0:
            return 0
        pose, k = np.zeros(3), 0
        for u, v in itertools.pairwise(path[: self.c.lookahead + 1]):
            rel = self._back_rel(u, v)
            if rel is None:
                break
            pose, k = compose(pose, np.asarray(rel, float)), k + 1
            if math.hypot(pose[0], pose[1]) >= REVERSE_LEAD:
                break
        return k

    def _goal_near(self, plan_cost: float, to_goal: float) -> bool:
        """Whether a step matches the goal image's features (for "reached"): only with a
        reach rule that counts them, and once the plan puts the goal within T's range
        (d_max) or T the goal near: a match less on most steps (on the diagnosis, 60+
        matches came at plan costs <= 28)."""
        if self.c.reach_matches <= 0 and self.c.reach_close <= 0:
            return False
        return plan_cost < float(self.bins[-1]) or to_goal < self.c.reach_threshold

    def _back_rel(self, u: int, v, links: bool = False):
        """The edge u -> v's odometry `rel` where it goes back along one episode (the far
        end behind the near one by that odometry), else None. Along edges only; with
        `links`, also a link within one episode (`_linked`), placed by the episode's
        odometry along its edges."""
        if v == GOAL:
            return None
        edge = self.g.get_edge_data(u, v, default={})
        rel = edge.get("rel") if edge.get("kind") == "along" else None
        if links and edge.get("kind") in ("verified", "shortcut") and self._linked(u, v):
            rel = self._offsets(u, LEG_HOPS).get(v)
            if rel is None:
                rel = self._offsets(u, LEG_HOPS, back=True).get(v)
        return rel if rel is not None and rel[0] <= -0.05 else None

    def _back_stretch(
        self, seq: list, start: np.ndarray, inliers: int, odometry: np.ndarray
    ) -> dict | None:
        """`nav.back_leg` (beyond the paper, with geometry and `nav.odometry_edges`): the
        plan `seq`, from a first node whose frame the view matches (its pose `start` in the
        robot's frame, by `inliers` agreeing features), going back along one episode: its
        along edges (with `nav.back_links`, its links within the episode too) while each
        next node is behind the last by their episode's odometry, up to the first node the
        plan puts within `LEG_GOAL` steps of the goal. Their places in the robot's odometry
        frame, where they add up to `back_leg` m or more, else None.

        T was never trained on going back in time and puts those links a little cheaper than
        the way on, so plans use them (benchmarks/NAVIGATION.md). Turned round to follow
        one, the robot faces the way no node of that street looks: localized to a node that
        faces its way, or to a spin's, the plan from there turns it back to the street's
        view, and from that view the plan again goes back. On the town's diagnosis the
        failed trials that stood within 2 m for a minute planned back along an episode on
        2953 of those steps (against 884 of their other steps). Committed to the stretch,
        the robot drives it by the wheels, as the episode's odometry places it."""
        pose = np.asarray(start, float)
        pts, nodes, length = [compose(odometry, pose)[:2]], [seq[0]], 0.0
        for u, v in itertools.pairwise(seq):
            rel = self._back_rel(u, v, links=True)
            if rel is None:
                break
            pose = compose(pose, np.asarray(rel, float))
            p = compose(odometry, pose)[:2]
            length += float(np.hypot(*(p - pts[-1])))
            pts.append(p)
            nodes.append(v)
            if self.dist.get(v, math.inf) < LEG_GOAL:  # the goal's own view decides from here
                break
        if length < self.c.back_leg:
            return None
        limit = LEG_SLACK * length / (self.ctl.vmax * self.ctl.dt) + LEG_TURN
        self.ctl.reset()
        return {
            "pts": np.array(pts),
            "nodes": nodes,
            "steps": 0,
            "limit": limit,
            "inliers": inliers,
            "rest": self.path_from(nodes[-1])[1:],  # the plan on from it (redone: no stretch)
        }

    def _linked(self, u: int, v: int) -> bool:
        """`nav.back_links`: a verified link or a shortcut between two nodes of one
        episode, which the episode's odometry places too (`LEG_HOPS` edges along it)."""
        a, b = self.g.nodes[u], self.g.nodes[v]
        if not self.c.back_links or "episode" not in a or "episode" not in b:
            return False
        return chain_of(a) == chain_of(b)

    def _leg_step(self, e, here, odometry, t0, t1, scope="leg") -> StepInfo | None:
        """One step along the stretch `_back_stretch` committed to: pure pursuit of the
        first of its places `carrot_m` or more from the robot, by odometry alone (no
        localization: the view faces away from its frames; o_t is the stretch's node
        nearest the robot by that odometry). None once its last place is reached (within
        `LEG_END` m, or passed: o_t is its last node, and the plan goes on from there), or
        after its steps run out (held up on the way: o_t is looked for afresh)."""
        leg = self._leg
        leg["steps"] += 1
        xy, pts = np.asarray(odometry[:2], float), leg["pts"]
        far = np.hypot(*(pts - xy).T)
        at = j = int(np.argmin(far))  # the nearest place (o_t), then the carrot beyond it
        while j < len(pts) - 1 and far[j] < self.c.carrot_m:
            j += 1
        way = pts[-1] - pts[-2]  # the stretch's last leg: passed its end, along it
        passed = j == len(pts) - 1 and float(np.dot(xy - pts[-1], way)) > 0
        if far[-1] < LEG_END or passed:
            self._leg = None
            self.last, self.lost = leg["nodes"][-1], 0  # where the robot now stands
            self._fix = None
            self.ctl.reset()
            return None
        if leg["steps"] > leg["limit"]:  # held up on the way: where it is, afresh
            self.forget()
            self._trail.append(xy.copy())  # this step's odometry, as step() had it
            self.ctl.reset()
            return None
        heading = math.atan2(*(pts[j] - pts[j - 1])[::-1]) if j > 0 else float(odometry[2])
        rel = compose(invert(np.asarray(odometry, float)), np.r_[pts[j], heading])
        v, w = self.ctl.command(np.asarray(odometry, float), rel)
        node = leg["nodes"][j]
        self.last = leg["nodes"][at]
        to_goal = self._t_to_goal(e)
        plan_cost = float(self.dist.get(node, math.inf))
        goal_matches = 0
        if self.geo is not None and here is not None and self._goal_near(plan_cost, to_goal):
            at_goal = self.geo.relative(here, self.goal_feat)
            goal_matches = at_goal.inliers if at_goal is not None else 0
        self._spin_sign = 0.0
        timings = step_timings(t0, t1, t1, time.perf_counter())  # no plan on the stretch
        return StepInfo(
            v,
            w,
            self.last,
            scope,
            node,
            leg["nodes"][j:] + leg["rest"],
            rel,
            to_goal,
            plan_cost,
            timings=timings,
            inliers=leg["inliers"],  # the match the stretch was committed on
            route=leg["nodes"][at : j + 1],
            goal_matches=goal_matches,
        )

    def _reverse_command(self, odometry: np.ndarray, rel: np.ndarray) -> tuple[float, float]:
        """The PD controller backing towards a target behind: the forward controller's
        command for the robot turned round (the same target point in the odometry frame),
        with the speed reversed and at most `nav.reverse_speed` (the camera looks away)."""
        flipped = np.array([odometry[0], odometry[1], odometry[2] + math.pi])
        v, w = self.ctl.command(flipped, np.array([-rel[0], -rel[1], rel[2]]))
        return -min(v, self.c.reverse_speed), w

    # one control step --------------------------------------------------------------------
    def local_nodes(self, node: int) -> np.ndarray:
        """Nodes within `local_radius` steps of `node` along the graph, either way (the robot
        moves about a step per control step, and backs off after a bump), and the nodes a
        turn on the spot joins it to (the view changes all at once as the robot turns)."""
        turns = {m for m, k in self.g[node].items() if k.get("kind") == "turn"}
        near = both_ways(self.g, self.rev, node, self.c.local_radius)
        return np.fromiter(near | turns, int)

    def route_nodes(self) -> np.ndarray:
        """`nav.follow_route` (beyond the paper): where o_t is looked for first, the nodes
        o_t stood on the last few steps and the first `follow_route` nodes of the last
        step's plan, as far as `local_radius` steps of its cost. The paper looks around
        o_t's node every step, 15 steps either way across merges and shortcuts, so a
        look-alike beside the way can take o_t off it; the plan's own nodes are the places
        the robot should see next, and the plan from the one that matches goes on the
        same way. On the diagnosis, without the cut at `local_radius` o_t jumped more than
        5 m at once on 357 local steps against 63 (T's best poor match among 8 nodes ahead
        is often the furthest); with it, as many goals as without the rule, the robot lost
        on more of its steps (benchmarks/NAVIGATION.md). Off."""
        ahead, cost = [], 0.0
        for u, v in itertools.pairwise([None, *self._route[: self.c.follow_route]]):
            if v == GOAL:
                break
            cost += self.weight(u, v) if u is not None and self.g.has_edge(u, v) else 0.0
            if cost > self.c.local_radius:
                break
            ahead.append(v)
        return np.fromiter(dict.fromkeys([*self._passed, *ahead]), int)

    def off_route(self, nodes: np.ndarray) -> np.ndarray:
        """`nav.route_margin` (beyond the paper): the steps added to T's distance from the
        view to each of `nodes` that lies off the last step's plan and off the nodes o_t
        stood on lately, when o_t is chosen among them and the plan started from one: a
        look-alike beside the way, or a node of the same place facing another way, must be
        that much nearer than the plan's own to take the robot off it. Zeros without a
        plan (a trip's first step, after a search or a stall). At 4 and 8 steps: 23 and
        20 goals of 85 against 22, as long at one spot: the plan flips between the nodes
        of one spin, all on it (benchmarks/NAVIGATION.md). Off."""
        if self.c.route_margin <= 0 or not self._route:
            return np.zeros(len(nodes))
        on = np.isin(nodes, [*self._passed, *(n for n in self._route if n != GOAL)])
        return np.where(on, 0.0, self.c.route_margin) if on.any() else np.zeros(len(nodes))

    def steered(self, nodes: np.ndarray) -> np.ndarray:
        """The steps added to T's distance to each of `nodes` where o_t is chosen among
        them and where the plan starts: `off_route`'s and `gated`'s."""
        return self.off_route(nodes) + self.gated(nodes)

    def _from_o_t(self, e: torch.Tensor, nodes: np.ndarray, d: np.ndarray):
        """`nav.plan_from: o_t` (beyond the paper): the plan starts at o_t's node alone, not
        at whichever of T's `connect` best nodes is cheapest to the goal with T's distance to
        it. The route's first node stands where the robot is (`nav.odometry_anchor`), so a
        plan from a node T puts further off than o_t's, chosen because its way on is
        cheaper, drives as if from there; and as the view turns T's distances to those
        nodes move by tens of steps, and the plan with them. On the diagnosis the plan
        started at o_t's node on 32% of the town's steps (16% with o_t from the truth).
        From o_t it reached 41 goals of 160 against 41, and with o_t from the truth 21 of
        45 against 21: the robot turned round at the spins as long
        (benchmarks/NAVIGATION.md). Off."""
        k = np.nonzero(nodes == self.last)[0][:1]
        if len(k):
            return nodes[k], d[k]
        at = np.array([self.last])
        return at, self._t_to_nodes(e, at)

    def _by_odometry(self, here, nodes: np.ndarray, d: np.ndarray):
        """`nav.start_odometry` (beyond the paper): the plan's start candidates that o_t's
        node's episode reaches (`_episode_poses`), and that episode's nodes within
        `start_odometry` m, each weighed by the steps a robot standing at o_t's node (turned
        as the compass says) takes to turn to face it, drive there and turn to its heading,
        by that episode's odometry, at the graph's own steps per metre and per half turn
        (`_step_scale`); the rest keep T's. At a spot seen every way T's distances to its
        nodes move by tens of steps as the view turns, and the plan with them. With T from
        the sim's truth (these steps), o_t joined by 20 nodes (`nav.start_connect`), not 5,
        reached 11 of 15 goals against 7 (o_t, the goal's join and the pose from the truth
        too), and with T's own distances 7. Weighed so, all else learned: 62 goals of 210
        trials against 55, the town's trips all of the gain (benchmarks/NAVIGATION.md)."""
        poses = self._episode_poses(self.last)
        rel = self._rel(here, self.last) if here is not None and self.geo is not None else None
        me = np.array([0.0, 0.0, -rel.turn if rel is not None else 0.0])
        per_m, half = self._step_scale()
        near = [n for n, p in poses.items() if math.hypot(p[0], p[1]) <= self.c.start_odometry]
        cand = np.fromiter(dict.fromkeys([*map(int, nodes), *near]), int)
        by_t = dict(zip(map(int, nodes), map(float, d), strict=True))
        cost = np.array([by_t.get(int(n), 0.0) for n in cand])
        on = np.array([int(n) in poses for n in cand])
        if on.any():
            cost[on] = steps_between(me, np.array([poses[int(n)] for n in cand[on]]), per_m, half)
        return cand, cost

    def _step_scale(self) -> tuple[float, float]:
        """The graph's steps per metre along its episodes (frames between an along edge's
        ends over the odometry between them, median) and its steps per half turn (a turn
        edge's weight over its turn, median, as `graph.turn_steps` made them); computed
        once."""
        if self._scale is None:
            per_m, half = [], []
            for u, v, k in self.g.edges(data=True):
                rel = k.get("rel")
                if rel is None:
                    continue
                gap = math.hypot(rel[0], rel[1])
                if k.get("kind") == "turn" and abs(k.get("turn", 0.0)) > 1.0 and gap < 0.3:
                    half.append(float(k["weight"]) * math.pi / abs(float(k["turn"])))
                elif k.get("kind") == "along" and gap > 0.3:
                    a, b = self.g.nodes[u], self.g.nodes[v]
                    one = a.get("dataset_episode") == b.get("dataset_episode")
                    if one and a.get("frame") is not None and b.get("frame") is not None:
                        per_m.append(abs(b["frame"] - a["frame"]) / gap)
            self._scale = (
                float(np.median(per_m)) if per_m else 7.5,
                float(np.median(half)) if half else 10.0,
            )
        return self._scale

    def _episode_poses(self, node: int) -> dict:
        """The nodes along `node`'s episode (its edges with odometry, either way, within
        `GATE_HOPS`), each with its pose in `node`'s frame by that odometry; cached."""
        if node not in self._gate_poses:
            seen = self._offsets(node, GATE_HOPS)
            back = self._offsets(node, GATE_HOPS, back=True)
            self._gate_poses[node] = seen | {n: p for n, p in back.items() if n not in seen}
        return self._gate_poses[node]

    def _gate_from(self, route: list) -> None:
        """`nav.motion_gate`: the robot placed at o_t's node or the route's first, where
        this step's view shares `gate_anchor` agreeing features with its frame (the one
        sharing more), turned as the features say; else the last anchor kept, as far as
        `gate_m` of driving from it."""
        if self.c.motion_gate <= 0 or self._odo is None:
            return
        g = self._gate
        if g is not None:
            g["driven"] += float(np.hypot(*(self._odo[:2] - g["xy"])))
            g["xy"] = self._odo[:2].copy()
            if g["driven"] > self.c.gate_m:
                self._gate = None
        best = None
        for n in dict.fromkeys([self.last, *route[:1]]):
            rel = self._rels.get(n) if n is not None and n != GOAL else None
            enough = rel is not None and rel.inliers >= self.c.gate_anchor
            if enough and (best is None or rel.inliers > best[1].inliers):
                best = (int(n), rel)
        if best is None:
            return
        n, rel = best
        self._gate = {
            "robot": np.array([0.0, 0.0, -rel.turn]),  # the robot in the node's frame
            "odo": self._odo.copy(),
            "poses": self._episode_poses(n),
            "driven": 0.0,
            "xy": self._odo[:2].copy(),
        }

    def gated(self, nodes: np.ndarray) -> np.ndarray:
        """`nav.motion_gate` (beyond the paper, with geometry): the steps added to T's
        distance from the view to each of `nodes`, where o_t is chosen among them and the
        plan started from one. From the last anchor (a node whose frame the view matched
        well, `_gate_from`) the wheel odometry says where the robot is in that node's
        episode; a node of it further than `motion_gate` m (plus a tenth of the way
        driven since) from there costs `gate_weight` steps a metre beyond, and a node the
        episode's odometry does not reach (another episode's, across a merge or a
        shortcut) `gate_other` steps. On the diagnosis most local steps that lost the
        robot moved o_t 1-4 m at a time (median 2.8), from a node already 3-5 m off. At 1 m
        it reached 20 goals of 85 against 22, lost on 33% and 58% of the town's and the
        park's steps against 36% and 61%; with `gate_global` 23, and 14 of the next draws'
        75 against 19 (benchmarks/NAVIGATION.md). Off. Zeros without an anchor."""
        g = self._gate
        if self.c.motion_gate <= 0 or g is None or self._odo is None:
            return np.zeros(len(nodes))
        at = compose(g["robot"], compose(invert(g["odo"]), self._odo))
        slack = self.c.motion_gate + 0.1 * g["driven"]
        out = np.full(len(nodes), self.c.gate_other)
        for i, n in enumerate(nodes):
            p = g["poses"].get(int(n))
            if p is not None:
                out[i] = self.c.gate_weight * max(
                    0.0, math.hypot(p[0] - at[0], p[1] - at[1]) - slack
                )
        return out

    def forget(self) -> None:
        """Drop what earlier frames said about where the robot is."""
        self.last = None
        self.lost = 0
        self._rechecks = 0
        self._pending = None
        self._matched = None
        self._trail.clear()
        self._route = []
        self._passed.clear()
        self._gate = None
        self._fix = None
        self._leg = None
        if self.filter is not None:
            self.filter.reset()

    def to_verify(self, cand: np.ndarray, d: np.ndarray, cutoff: float, e=None) -> np.ndarray:
        """The indices into `cand` that `verify` asks, in turn: the first `nav.verify` under
        `cutoff` by T's distance `d`, or with `nav.verify_by: cosine` and the view's
        embedding `e`, by the cosine with it."""
        if self.c.verify_by == "cosine" and e is not None:
            order = np.argsort(-self._cosine(e, cand), kind="stable")
        else:
            order = np.argsort(d)
        return order[d[order] < cutoff][: self.c.verify]

    def verify(self, here, cand: np.ndarray, d: np.ndarray, cutoff: float, need: int = 0, e=None):
        """Spatial verification (beyond the paper): of the `nav.verify` candidates T puts
        nearest (under `cutoff`), the index of the one whose recorded frame shares the most
        agreeing matched features with `here` (at least `nav.geometry_min_inliers`, and at
        least `need`); None without geometry or when none agrees. T compares two summaries
        of the views and calls a look-alike as near as the place; the features' arrangement
        tells them apart. With `nav.verify_by: cosine` and the view's embedding `e`, the
        candidates under `cutoff` whose embeddings are nearest `e` by cosine are asked
        instead. Once the view has been matched with `nav.match_budget` nodes this step,
        only those are asked."""
        if self.geo is None or here is None or self.c.verify <= 0:
            return None
        best, score = None, max(0, need - 1)
        for k in self.to_verify(cand, d, cutoff, e):
            if not self._may_match(here, int(cand[k])):
                continue
            rel = self._rel(here, int(cand[k]))
            if rel is not None and rel.inliers > score:
                best, score = int(k), rel.inliers
        self.verified = score if best is not None else 0  # agreeing features of the best
        return best

    def localize_once(
        self, e: torch.Tensor, here=None, need: int = 0
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """One frame, no history (the paper's localization): all nodes' nearest neighbours
        in embedding space, T(o, each), and the node o is localized to: T's best, or with
        `here` (the frame's features) the best verified one (by at least `need` agreeing
        features), and then only the candidates around it along the graph. With `need`,
        None for the node when none verifies."""
        nodes = self._nearest(e, self.c.candidates)
        d = self._t_to_nodes(e, nodes)
        k = self.verify(here, nodes, d, self.c.goal_cutoff, need, e)
        if k is None:
            return nodes, d, (None if need > 0 else int(nodes[np.argmin(d)]))
        at = int(nodes[k])
        keep = np.isin(nodes, self.local_nodes(at))
        return nodes[keep], d[keep], at

    def localize_start(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """`image` localized as a trip's first step localizes it (`localize_once` with the
        view's features); `verified` then says how many agreeing features verified it (0:
        none, or no geometry)."""
        here = self.geo.features(image) if self.geo is not None else None
        self.verified = 0
        return self.localize_once(self.embed(image), here)

    def start_match(self, image: np.ndarray) -> tuple[int, int]:
        """The node `localize_start` puts `image` at, and its agreeing features."""
        _, _, at = self.localize_start(image)
        return at, self.verified

    def start_plan(self, image: np.ndarray) -> tuple[int, int, float]:
        """`start_match`, and the plan's cost to the goal from there (`set_goal` first): as
        a step joins o_t, T's `connect` best candidates plus each one's distance to o_G
        (inf where none reaches it)."""
        nodes, d, at = self.localize_start(image)
        order = np.argsort(d)[: self.c.connect]
        cost = d[order] + np.array([self.dist.get(int(n), math.inf) for n in nodes[order]])
        return at, self.verified, float(cost.min()) if cost.size else math.inf

    def localize(self, e: torch.Tensor, here=None) -> tuple[np.ndarray, np.ndarray, str, int]:
        """Candidate nodes for o_t's edges, T(o_t, each), the scope they came from, and the
        node o_t is localized to.

        The temporal prior: the robot cannot jump, so it is looked for around the last node
        it was localized to. Only when nothing there matches for `relocalize_after` steps in
        a row (or at the start) do all nodes' nearest neighbours in embedding space compete:
        a place that merely looks like the current view, elsewhere, must not pull the robot
        off its path for one bad frame. With `nav.localization: filter` a belief over the
        nodes does this instead (`_filtered`)."""
        self._rels, self._rels_here = {}, here  # a new view (tests reuse one with new tables)
        if self.filter is not None:
            return self._filtered(e)
        self._views.append((e, here))
        stored = getattr(self.node_features, "stored", False)
        if self._rechecks > 0 and stored and here is not None and self.c.relocalize_matches > 0:
            # the trip started on a weak match (fewer than `relocalize_matches` features):
            # a global search every step until one verifies, for the first
            # `relocalize_after` steps. On the diagnosis 2 of 15 trips started 30-60 m off
            # on a match of 10 features or none, and the nodes around the wrong one matched
            # well enough locally to keep the robot there for 25-170 steps; the rechecks
            # that found the place did so at once. Searching on for the whole of a trip
            # that never verified put the practice step's p95 at 23 ms (20 ms target)
            self._rechecks -= 1
            found, fd, at = self.localize_once(e, here, self.c.relocalize_matches)
            if at is not None:
                self._rechecks, self.lost = 0, 0
                return found, fd, "global", at
        if self.last is not None and self._route and self.c.follow_route > 0:
            nodes = self.route_nodes()
            d = self._t_to_nodes(e, nodes)
            if d.min() < self.c.local_threshold:
                self.lost, self._pending = 0, None
                return nodes, d, "local", int(nodes[np.argmin(d)])
            if self.lost < self.c.relocalize_after:
                self.lost += 1
                return nodes, d, "local", self._poor_step(e, nodes, d, here)
            self._route = []  # off the plan: around o_t's node now, then a global search
        if self.last is not None:
            nodes = self.local_nodes(self.last)
            d = self._t_to_nodes(e, nodes)
            if d.min() < self.c.local_threshold:
                self.lost, self._pending = 0, None
                nodes, d = self._on_chain(nodes, d, here, stored)
                return nodes, d, "local", int(nodes[np.argmin(d + self.steered(nodes))])
            self.lost += 1
            if self.lost <= self.c.relocalize_after:
                return nodes, d, "local", self._poor_step(e, nodes, d + self.gated(nodes), here)
        # verified at every relocalization where the graph came with its nodes' features
        # (computed by the learner with the build); else only where the trip starts, since
        # computing up to `nav.verify` nodes' features on first use (decoding their video)
        # does not fit the control step's budget
        first = self.last is None
        if not first and self._still():
            return nodes, d, "local", self._poorly_matched(e, nodes, d, here)
        if first or not stored or self.c.relocalize_matches <= 0 or here is None:
            self.lost = 0
            self.verified = 0
            nodes, d, at = self.localize_once(e, here if first or stored else None)
            if first and self.c.recheck_start and self.verified < self.c.relocalize_matches:
                self._rechecks = self.c.relocalize_after
            return nodes, d, "global", at
        # mid-trip (beyond the paper): the robot moves to another part of the graph only
        # where that node's frame shares `nav.relocalize_matches` agreeing features with
        # o_t. On the diagnosis most trips that got lost were sent 20-50 m off by one global
        # relocalization to a look-alike, which T calls as near as the place. Until one
        # verifies, o_t stays where it was, and the global search is tried every step
        found, fd, at = self.localize_once(e, here, self.c.relocalize_matches)
        if self.c.gate_global and at is not None and self.gated(np.array([at]))[0] > 0:
            at = None  # `nav.gate_global`: not where the odometry from the anchor says
        if at is None or not self._agreed(at, nodes) or not self._trailed(at, nodes):
            return nodes, d, "local", self._poorly_matched(e, nodes, d, here)
        self.lost = 0
        return found, fd, "global", at

    def _poorly_matched(self, e: torch.Tensor, nodes: np.ndarray, d: np.ndarray, here=None) -> int:
        """o_t's node where none of the `nodes` around the last one matches the view under
        `local_threshold` (T's distances `d`) and no global search moved it, by
        `nav.unmatched`: T's best of them (best, the paper); the last node itself (hold);
        T's best of the nodes that the last matched node's episode puts as far from it as
        the robot has driven since (driven; the last node where there is none); or
        whichever of T's `nav.verify` best of them shares the most agreeing features with
        the view (verified, as a global search picks; the last node where none does, and
        T's best where the graph came without its nodes' features). A poor best match
        moves o_t up to `local_radius` steps a frame, across merges and shortcuts too, and
        on across the frames that follow, while the robot drives about one. On the
        diagnosis two steps in three match poorly; with `best`, 251 of the 313 local steps
        that lost the robot were such steps, and so were 179 of the 226 that found it.
        Verified (shipped, with `nav.match_budget`), the robot was lost on 45% of the steps
        against 50%, and the trips reached 26 goals of 85 against 21; hold and driven had
        reached 22 and 20 (benchmarks/NAVIGATION.md)."""
        if self.c.unmatched == "best" or self.last is None:
            return int(nodes[np.argmin(d)])
        if self.c.unmatched == "verified":
            if here is None or not getattr(self.node_features, "stored", False):
                return int(nodes[np.argmin(d)])  # no node's features without decoding video
            verified = self.verified  # what the trip's first search said, for its rechecks
            k = self.verify(here, nodes, d, math.inf, e=e)
            self.verified = verified
            return self.last if k is None else int(nodes[k])
        if self.c.unmatched == "hold" or self._matched is None or not self._trail:
            return self.last
        anchor, xy = self._matched
        ahead = self._as_far(anchor, float(np.hypot(*(self._trail[-1] - xy))))
        if ahead.size == 0:
            return self.last
        return int(ahead[np.argmin(self._t_to_nodes(e, ahead))])

    def _poor_step(self, e: torch.Tensor, nodes: np.ndarray, d: np.ndarray, here) -> int:
        """o_t's node on a step whose `nodes` match the view poorly (`_poorly_matched`);
        where the features confirm it (`_seen_at`) the step counts as matched."""
        at = self._poorly_matched(e, nodes, d, here)
        if self._seen_at(here, at):
            self.lost, self._pending = 0, None
        return at

    def _seen_at(self, here, node: int) -> bool:
        """`nav.local_matches` (beyond the paper, with geometry): whether a poor local
        match's node shares that many agreeing features with the view, so that the step
        counts as matched (no global search follows) though T put every node around o_t's
        beyond `local_threshold`. On the diagnosis two steps in three matched poorly, the
        robot mostly within 2 m of its node all the same, and after `relocalize_after` of
        them a global search could take o_t to a look-alike 15 m off that shared 38. Only
        the view's matches made this step (`_rel`'s), none more. At 25 the unmatched steps
        fell from 63% to 50% in the town, and the trips reached 21 goals of 85 against
        22, lost as often (benchmarks/NAVIGATION.md). Off."""
        if self.c.local_matches <= 0 or here is None or self.geo is None:
            return False
        if here is not self._rels_here or node not in self._rels:
            return False
        rel = self._rels[node]
        return rel is not None and rel.inliers >= self.c.local_matches

    def _as_far(self, anchor: int, metres: float, band: float = 1.0) -> np.ndarray:
        """The nodes along `anchor`'s episode (its edges with odometry, either way) whose
        distance from it by that odometry is within `band` m of `metres`."""
        hops = int(metres / 0.5) + 2  # kept nodes lie about 1 m apart along an episode
        seen = self._offsets(anchor, hops)  # the way the episode drove first, then back
        seen |= {n: p for n, p in self._offsets(anchor, hops, back=True).items() if n not in seen}
        return np.array(
            [n for n, p in seen.items() if abs(math.hypot(p[0], p[1]) - metres) <= band], int
        )

    def _agreed(self, at: int, around: np.ndarray) -> bool:
        """`nav.relocalize_agree` (beyond the paper): whether a verified global search's
        node `at` may take o_t there now. Near o_t's node (among `around`, its
        `local_nodes`) it may; elsewhere only once that many searches in a row have
        agreed, each landing among the nodes around the one before (the robot moves a
        step or so between them). On the diagnosis 37 verified relocalizations took o_t
        from within 5 m of the robot to a look-alike (1887 steps lost), while 98 found
        the place again; the hope was that one frame of a look-alike verifies and the
        next ones, seen from a little further on, do not. They mostly do:
        at 2 the robot was lost on as many steps and reached 18 goals of 60 against 21
        (benchmarks/NAVIGATION.md). Off."""
        if self.c.relocalize_agree <= 1 or at in around:
            self._pending = None
            return True
        if self._pending is not None and at in self.local_nodes(self._pending[0]):
            self._pending = (at, self._pending[1] + 1)
        else:
            self._pending = (at, 1)
        if self._pending[1] < self.c.relocalize_agree:
            return False
        self._pending = None
        return True

    def _trailed(self, at: int, around: np.ndarray, k: int | None = None) -> bool:
        """`nav.relocalize_trail` (beyond the paper): whether a verified global search's
        node `at`, away from o_t's (`around`: its `local_nodes`), also explains where the
        robot was: T's best match for the view from that many control steps back, among
        the nodes within `local_radius` + that many steps of `at` (either way), must be
        no worse than its best among those as near o_t's node. A look-alike that
        verifies in this frame is a place the robot did not come from; the view a few
        metres back is another picture, taken where the robot truly was. (Views that
        got the robot lost match nothing well: T's best for them is a median 20-34
        steps off even around the true place, so the two are compared, not held to
        `local_threshold`.) Where the trip is younger than that, the search decides
        alone. `k` asks with another number of steps back (at most `relocalize_trail`:
        the views kept). At 10 on the diagnosis it held back about a quarter of the
        relocalizations that found the robot and of those that lost it alike; the robot
        was lost on more of its steps (48% against 44.5%) and reached 24 goals of 90
        against 21. With `nav.trail_by: features` (the view back's ORB features on each
        side, `trail_features`) it reached as many goals as without it, 21 of 90, and the
        robot was lost as often (benchmarks/NAVIGATION.md). Off."""
        k = self.c.relocalize_trail if k is None else k
        if k <= 0 or at in around or len(self._views) <= k:
            return True
        if self.c.trail_by == "features" and self.geo is not None:
            there, mine = self.trail_features(at, k)
            return there >= mine
        there, mine = self.trail_fit(at, k)
        return there <= mine

    def _trail_sides(self, at: int, k: int) -> list[np.ndarray]:
        """The nodes within `local_radius` + k steps of `at`, and of o_t's node (either
        way; none without one)."""
        reach = k + self.c.local_radius
        return [
            np.fromiter(both_ways(self.g, self.rev, n, reach), int) if n is not None else None
            for n in (at, self.last)
        ]

    def trail_fit(self, at: int, k: int) -> tuple[float, float]:
        """T's best match for the view from `k` steps back among the nodes near `at`, and
        among those near o_t's node (`_trail_sides`; inf without one)."""
        past = self._views[-1 - k][0]
        return tuple(
            float(self._t_to_nodes(past, side).min()) if side is not None else math.inf
            for side in self._trail_sides(at, k)
        )

    def trail_features(self, at: int, k: int) -> tuple[int, int]:
        """`nav.trail_by: features`: the most agreeing ORB features between the view from
        `k` steps back and T's `nav.verify` best matches for it among the nodes near `at`,
        and among those near o_t's node (`_trail_sides`; 0 without one or without the
        view's features)."""
        past, feats = self._views[-1 - k]
        out = []
        for side in self._trail_sides(at, k):
            if side is None or feats is None:
                out.append(0)
                continue
            best = side[np.argsort(self._t_to_nodes(past, side))[: max(self.c.verify, 1)]]
            rels = [self.geo.relative(feats, self._node_features(int(n))) for n in best]
            out.append(max((r.inliers for r in rels if r is not None), default=0))
        return out[0], out[1]

    def _on_chain(self, nodes: np.ndarray, d: np.ndarray, here, stored: bool):
        """`nav.cross_matches` (beyond the paper, with geometry): the local candidates
        that are not on o_t's node's own episode (its along and turn edges within
        `local_radius`, either way) stay only where T's best of them shares that many
        agreeing features with the view, and then only that one. On the diagnosis, a
        local step sent o_t more than 5 m off 72 times in 60 trials, and in the park 27 of
        39 such jumps crossed a merge or a verified shortcut (look-alikes T and the
        features linked). Unchanged where nothing of the episode is left to choose from."""
        if self.c.cross_matches <= 0 or self.geo is None or here is None or not stored:
            return nodes, d
        one = self._one_episode()
        chain = both_ways(one, nx.reverse_view(one), self.last, self.c.local_radius)
        own = np.isin(nodes, list(chain))
        if own.all() or not own.any():
            return nodes, d
        keep = own.copy()
        k = int(np.argmin(np.where(own, np.inf, d)))  # T's best of the others
        if d[k] < d[own].min():
            rel = self._rel(here, int(nodes[k]))
            keep[k] = rel is not None and rel.inliers >= self.c.cross_matches
        return nodes[keep], d[keep]

    def _still(self) -> bool:
        """The robot drove less than `nav.still_m` over the last `relocalize_after` steps (by
        its odometry): it turned on the spot or stood, so it is where it was localized, and
        a view that matches nothing there is the view turning, not the robot elsewhere."""
        if self.c.still_m <= 0 or len(self._trail) < self._trail.maxlen:
            return False
        xy = np.stack(self._trail)
        return float(np.hypot(*np.diff(xy, axis=0).T).sum()) < self.c.still_m

    def _filtered(self, e: torch.Tensor) -> tuple[np.ndarray, np.ndarray, str, int]:
        """The Bayes filter's step: move the belief, score the most-believed nodes and the
        global candidates with T, weigh. o_t is where the belief peaks."""
        prior = self.filter.predict()
        scored = np.union1d(
            self.filter.support(prior, self.c.filter_support), self._nearest(e, self.c.candidates)
        )
        probs = self._t_probs_to_nodes(e, scored)
        # how near T puts o_t to each: E[exp(-d / scale)] under T's distance distribution
        near = (probs @ torch.exp(-self.bins / self.c.filter_scale)).numpy()
        belief = self.filter.update(prior, scored, near)
        at = int(scored[np.argmax(belief[scored])])
        # o_t's edges go to the most-believed nodes around the peak (a look-alike elsewhere
        # with a little belief must not start the plan)
        around = np.nonzero(np.isin(scored, self.local_nodes(at)))[0]
        top = around[np.argsort(-belief[scored[around]])][: self.c.connect]
        return scored[top], (probs[top] @ self.bins).numpy(), "filter", at

    def lookahead(self, e: torch.Tensor, path: list) -> int:
        """Index of the waypoint on `path`: the first node at least `waypoint_min` steps
        from o_t (the paper hands the controller the next node; the node the robot stands at
        gives P nothing to steer by). With `nav.skip_passed` (beyond the paper), not a node
        the robot has passed: one that T puts nearer to o_t than o_t to it. T is directed,
        and a node a little behind is "far" from o_t by T(o_t, n) alone; P and the compass
        would then steer on past it, the plan would hand it over again, and the robot
        circles there."""
        nodes = [n for n in path[: self.c.lookahead] if n != GOAL]
        if not nodes:
            return 0
        d = self._t_to_nodes(e, np.array(nodes))
        ok = d >= self.c.waypoint_min
        if self.c.skip_passed:
            ok &= self._t_from_nodes(e, np.array(nodes)) >= d
        far = np.nonzero(ok)[0]
        return int(far[0]) if len(far) else min(len(nodes), len(path) - 1)

    @torch.no_grad()
    def step(self, image: np.ndarray, odometry: np.ndarray) -> StepInfo:
        if self.dist is None:
            raise RuntimeError("set_goal() first")
        t0 = time.perf_counter()
        feats = self._worker().submit(self.geo.features, image) if self.geo is not None else None
        e = self.embed(image)
        here = feats.result() if feats is not None else None
        t1 = time.perf_counter()
        self._trail.append(np.asarray(odometry[:2], float))
        self._odo = np.asarray(odometry, float)
        if self._fix is not None:
            self._fix = (*self._fix[:3], self._fix[3] + 1)
        if self._leg is not None:
            info = self._leg_step(e, here, self._odo, t0, t1)
            if info is not None:
                return info
        nodes, d, scope, self.last = self.localize(e, here)
        if self.lost == 0:  # matched around its node, or found by a search
            self._matched = (self.last, self._trail[-1])
        order = np.argsort(d)[: self.c.start_connect or self.c.connect]
        nodes, d = nodes[order], d[order]
        if self.c.plan_from == "o_t" and self.last is not None:
            nodes, d = self._from_o_t(e, nodes, d)
        elif self.c.start_odometry > 0 and self.last is not None:
            nodes, d = self._by_odometry(here, nodes, d)
        to_goal = self._t_to_goal(e)
        cost = d + np.array([self.dist.get(int(n), math.inf) for n in nodes])
        cost += self.steered(nodes)  # the plan's start kept on the plan, where odometry says
        best = int(np.argmin(cost))
        # straight to the goal only over an edge the graph would keep: T saturates towards
        # d_max, so a far goal always looks cheaper than any path to it
        straight = to_goal + self.direct_penalty
        direct = straight < self.c.goal_cutoff and (
            straight <= cost[best] or not np.isfinite(cost[best])
        )
        back = 0  # nodes of the route driven in reverse (`nav.reverse_speed`)
        way = self._place_way(odometry) if self.c.place_exit else None
        if way is not None:  # the place's way out: turn to it, then drive it
            way["err"] = math.remainder(way["heading"] - float(odometry[2]), 2 * math.pi)
            way["phase"] = "turn" if abs(way["err"]) > PLACE_FACED else "out"
            plan_cost, path = float(self.dist[way["next"]]), [way["node"]]
            path += self.path_from(way["next"])
            k = self._carrot(path, 1) if self.c.odometry_edges and self.c.carrot_m > 0 else 1
            ahead = []  # no turn edge's turn: the way out's own
            route, path = path[: k + 1], path[k:]
            waypoint = path[0]
            target = self.goal_emb if waypoint == GOAL else self.emb[waypoint]
        elif direct or not np.isfinite(cost[best]):
            waypoint, target, plan_cost, path, route = GOAL, self.goal_emb, to_goal, [GOAL], []
            ahead = []
        else:
            plan_cost, path = float(cost[best]), self.path_from(int(nodes[best]))
            path = self._turned_to(path, here)
            path = self._crossed_to(path, here)
            back = self._backwards(path)
            k = back or self.lookahead(e, path)
            if not back and self.c.odometry_edges and self.c.carrot_m > 0:
                k = self._carrot(path, k)
            ahead = path[:2]  # o_t's node and the next: a turn on the spot starts there
            route, path = path[: k + 1], path[k:]
            waypoint = path[0]
            target = self.goal_emb if waypoint == GOAL else self.emb[waypoint]
        if self.c.follow_route > 0 or self.c.route_margin > 0:
            self._passed.append(self.last)
            self._route = route + path[1:] if way is None and route else []
        t2 = time.perf_counter()
        if back:  # the episode's odometry from the route's first node (P knows views ahead)
            target = self.emb[route[0]]
        pose = self.head_p(e[None], target[None])[0].numpy()
        geo, goal_matches = None, 0
        anchored = None  # the route's first node's pose, where its frame matches
        if self.geo is not None:
            there = self.goal_feat if waypoint == GOAL else self._node_features(waypoint)
            if back:
                there = self._node_features(route[0])
            driven = self._driven(route) if self.c.odometry_edges and not back else None
            if driven is not None:  # the route's first node, and the episode's way on from it
                at, anchor = route[0], self._node_features(route[0])
                geo = self._rel(here, route[0])
                lead = None
                if self.c.odometry_anchor == "localized" and self.last != at:
                    lead = self._lead(self.last, at)  # o_t's node, where odometry reaches
                if lead is not None:  # it stands where the robot is, if its frame matches
                    feats = self._node_features(self.last)
                    mine = self._rel(here, self.last)
                    if mine is not None:
                        at, anchor, geo, driven = self.last, feats, mine, compose(lead, driven)
                if geo is not None:
                    start = self._anchor(e, at, geo)
                    self._fix = (at, start, self._odo.copy(), 0)
                    if at == route[0]:
                        anchored = (start, geo.inliers)
                    pose, there = compose(start, driven), anchor
                elif self.c.anchor_unmatched != "waypoint":
                    start = (
                        self._carried(route[0]) if self.c.anchor_unmatched == "odometry" else None
                    )
                    if start is None:
                        start = self._p_anchor(e, route[0])
                    pose = compose(start, driven)
            if geo is None and there is not None:  # a blank frame has no features to match
                node = route[0] if back else (None if waypoint == GOAL else waypoint)
                geo = self.geo.relative(here, there) if node is None else self._rel(here, node)
                pose = blend(pose, geo)
            if self._goal_near(plan_cost, to_goal):
                at_goal = geo if waypoint == GOAL else self.geo.relative(here, self.goal_feat)
                goal_matches = at_goal.inliers if at_goal is not None else 0
        self._gate_from(route)  # `nav.motion_gate`: this step's matches, o_t's and the route's
        leg = self.c.back_leg > 0 and not back and way is None and bool(route)
        if leg and anchored is None and self.c.back_links and here is not None:
            first = self._rel(here, route[0]) if self.geo is not None else None
            if first is not None:  # a link first: no odometry placed the route
                anchored = (self._anchor(e, route[0], first), first.inliers)
        if leg and anchored is not None and anchored[1] >= LEG_MATCHES:
            self._leg = self._back_stretch(route + path[1:], *anchored, self._odo)
            if self._leg is not None:
                kept = self.last, self.lost, self._fix
                info = self._leg_step(e, here, self._odo, t0, t1, scope)
                if info is not None:
                    return info
                self.last, self.lost, self._fix = kept  # done at once: this step's plan
        if back:  # the route's first node placed by P and the features, then odometry
            pose = compose(pose, self._driven(route))
        odometry = np.asarray(odometry, float)
        if bool(back) != self._reversed:  # P's target and the PD's memory face the other way
            self.ctl.reset()
            self._reversed = bool(back)
        if back:
            v, w = self._reverse_command(odometry, pose)
        else:
            v, w = self.ctl.command(odometry, pose)
        spin = None  # an angular speed to turn in place at, instead of P's way
        if back:
            self._unmatched = 0
        elif self._searching(waypoint, geo, there if self.geo is not None else None):
            spin = float(
                np.clip(self._search_sign * self.c.search_turn, -self.ctl.wmax, self.ctl.wmax)
            )
        turning = None if back else self._turning(ahead)
        if turning is not None:
            spin = turning
        if way is not None and way["phase"] == "turn":  # by odometry, the short way round
            v, w, spin = 0.0, math.copysign(way["rate"], way["err"]), None
            self.ctl.reset()
        elif way is not None:
            spin = None  # driving out: no search turn nor a turn edge's
        if spin is not None and self._may_spin(odometry[:2]):
            v, w = 0.0, spin
            self._spun += abs(spin) * self.ctl.dt
            self._spun_at = odometry[:2].copy()
            self.ctl.reset()  # the target P gave while facing away is not kept
        elif (
            not back
            and v <= 0.1 * self.ctl.vmax
            and abs(w) >= 0.3
            and self._held(self.ctl.prev_alpha) != self.ctl.prev_alpha
        ):  # P's waypoint about behind: on the way the robot turns already
            w = math.copysign(w, self._spin_sign)
        if not back and not (way is not None and way["phase"] == "turn"):
            w = self._committed(v, w)
        self._spin_sign = (
            math.copysign(1.0, w) if abs(v) <= 0.1 * self.ctl.vmax and abs(w) >= 0.3 else 0.0
        )
        timings = step_timings(t0, t1, t2, time.perf_counter())
        return StepInfo(
            v,
            w,
            self.last,
            scope,
            waypoint,
            path,
            pose,
            to_goal,
            plan_cost,
            timings=timings,
            inliers=geo.inliers if geo is not None else 0,
            route=route,
            goal_matches=goal_matches,
        )


def step_timings(t0: float, t1: float, t2: float, t3: float) -> dict:
    """A step's timings (ms) from its clock readings: embedded by t1, planned by t2, done."""
    return {
        "embed_ms": 1e3 * (t1 - t0),
        "plan_ms": 1e3 * (t2 - t1),
        "control_ms": 1e3 * (t3 - t2),
        "step_ms": 1e3 * (t3 - t0),
    }


def both_ways(g: nx.DiGraph, rev: nx.DiGraph, node: int, cutoff: float) -> set:
    """The nodes within `cutoff` steps of `node` along `g` either way (`rev`: `g`
    reversed), `node` among them."""
    ahead = nx.single_source_dijkstra_path_length(g, node, cutoff=cutoff, weight="weight")
    behind = nx.single_source_dijkstra_path_length(rev, node, cutoff=cutoff, weight="weight")
    return ahead.keys() | behind.keys()


def steps_between(a: np.ndarray, b: np.ndarray, spm: float, half_turn: float = 10.0):
    """The steps a differential-drive robot takes from pose(s) a to pose(s) b (x, y,
    heading; one each, or rows): turn to face b, drive there at `spm` steps per metre, turn
    to b's heading (`half_turn` steps per half turn, as `graph.turn_steps`). A place behind
    costs the turn round and back. `nav.start_odometry` weighs the plan's start by it;
    `benchmarks/nav_diagnosis.py --oracle-t` is T by it, from the sim's truth."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    dx, dy = (b[:, 0] - a[:, 0]), (b[:, 1] - a[:, 1])
    gap = np.hypot(dx, dy)
    way = np.where(gap > 0.3, np.arctan2(dy, dx), a[:, 2])  # on the spot: no turn to face it
    turns = np.abs(wrap(way - a[:, 2])) + np.abs(wrap(b[:, 2] - way))
    return spm * gap + half_turn * turns / np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose b, given in the frame of pose a, in a's own frame (x, y, theta)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array(
        [
            a[0] + c * b[0] - s * b[1],
            a[1] + s * b[0] + c * b[1],
            math.remainder(a[2] + b[2], 2 * math.pi),
        ]
    )


def invert(a: np.ndarray) -> np.ndarray:
    """The frame of pose a's parent, given in a's frame: compose(a, invert(a)) is 0.
    (learner.pairs.relative_pose(a, 0) is the same; agent/ does not import learner/.)"""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]])


def bumped_edge(graph: nx.DiGraph, info: StepInfo) -> tuple | None:
    """The graph edge a step had the robot on: the first of its planned route to the
    waypoint (or o_t's node to the waypoint, for a step that carries no route)."""
    u, v = (info.route[0], info.route[1]) if len(info.route) > 1 else (info.localized, None)
    if v is None:
        v = info.path[0] if info.path else None
    if v is None or v == GOAL or not graph.has_edge(u, v):
        return None
    return u, v


class Watchdog:
    """Stops a robot when no command arrives within `timeout` seconds (a control loop that
    hangs must not leave a real robot driving). `kick()` after every command."""

    def __init__(self, robot, timeout: float):
        self.robot, self.timeout = robot, timeout
        self._last = time.monotonic()
        self._stop = threading.Event()
        self.fired = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def kick(self) -> None:
        self._last = time.monotonic()

    def _run(self) -> None:
        while not self._stop.wait(self.timeout / 4):
            if time.monotonic() - self._last > self.timeout:
                self.robot.stop()
                self.fired += 1
                self._last = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
