"""Self-goals for practice: which remembered observation to try to reach next.

The paper samples previously observed images as goals (`uniform`). Beyond it, and combined
in the order given by `practice.goal_strategy`:
- `curriculum`: only goals within a band of graph distance that starts near and widens as
  the rolling success rises (narrowing again when it falls);
- `weak`: goals are weighted towards places visited little and goals that failed before.
Never a goal the current graph cannot reach from where the robot is localized, and, with
`practice.min_reachable`, none from a start that reaches only a corner of the graph. Each
choice says why it was made.

Goal statistics are kept by observation (dataset episode, frame), not node id: node ids
change with every graph rebuild, observations do not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from agent.config import GOAL_STRATEGIES, PracticeConfig


def obs_key(g: nx.DiGraph, node) -> tuple[int, int]:
    d = g.nodes[node]
    return int(d["dataset_episode"]), int(d["frame"])


@dataclass
class GoalStats:
    """What practice has done so far, by observation."""

    tries: dict = field(default_factory=dict)  # goal obs -> trips to it
    fails: dict = field(default_factory=dict)  # goal obs -> failed trips
    visits: dict = field(default_factory=dict)  # obs -> times the robot was localized there
    recent: list = field(default_factory=list)  # outcomes (True: reached), newest last

    def record(self, goal: tuple, reached: bool, visited=()) -> None:
        self.tries[goal] = self.tries.get(goal, 0) + 1
        if not reached:
            self.fails[goal] = self.fails.get(goal, 0) + 1
        for v in visited:
            self.visits[v] = self.visits.get(v, 0) + 1
        self.recent.append(bool(reached))

    def rolling(self, n: int) -> float | None:
        last = self.recent[-n:]
        return sum(last) / len(last) if last else None


@dataclass
class Choice:
    node: int
    why: dict


class GoalProposer:
    def __init__(self, config: PracticeConfig, rng: np.random.Generator):
        bad = [s for s in config.goal_strategy if s not in GOAL_STRATEGIES]
        if bad or not config.goal_strategy:
            raise ValueError(
                f"practice.goal_strategy: {bad or 'empty'} (use {', '.join(GOAL_STRATEGIES)})"
            )
        self.c, self.rng = config, rng
        self.band = config.curriculum_start
        self._since = 0  # trips since the band last changed

    def update_band(self, stats: GoalStats) -> None:
        """After each `rolling` trips: widen the curriculum band if they went well, narrow it
        if they went badly."""
        self._since += 1
        if "curriculum" not in self.c.goal_strategy or self._since < self.c.rolling:
            return
        self._since = 0
        r = stats.rolling(self.c.rolling)
        if r >= self.c.curriculum_up:
            self.band = min(self.c.curriculum_max, self.band * self.c.curriculum_growth)
        elif r <= self.c.curriculum_down:
            self.band = max(self.c.curriculum_start, self.band / self.c.curriculum_growth)

    def propose(self, g: nx.DiGraph, here: int | None, stats: GoalStats) -> Choice | None:
        """A goal node reachable from `here` (None: anywhere), or None when there is none."""
        if here is not None and here in g:
            dist = nx.single_source_dijkstra_path_length(g, here, weight="weight")
            if len(dist) < self.c.min_reachable * g.number_of_nodes():
                # a corner of the graph with no way out (one episode's nodes that T links
                # into it but not back): in a demo run the robot started in one of 13 nodes
                # and practised on goals 1-5 m away, reached in a second, 11 trips running
                return None
        else:
            dist = dict.fromkeys(g.nodes, 0.0)
        nodes = np.array([n for n, d in dist.items() if d >= self.c.min_steps or here is None])
        if here is not None:
            nodes = nodes[nodes != here] if len(nodes) else nodes
        if not len(nodes):
            return None
        d = np.array([dist[n] for n in nodes])
        why = {"strategy": "+".join(self.c.goal_strategy), "reachable": int(len(nodes))}
        if "curriculum" in self.c.goal_strategy:
            inside = d <= self.band
            if not inside.any():  # nothing in the band: the nearest reachable ones
                inside = d <= np.min(d)
            nodes, d = nodes[inside], d[inside]
            why["band_steps"] = round(float(self.band), 1)
        w = np.ones(len(nodes))
        if "weak" in self.c.goal_strategy:
            keys = [obs_key(g, n) for n in nodes]
            visits = np.array([stats.visits.get(k, 0) for k in keys], float)
            fails = np.array([stats.fails.get(k, 0) for k in keys], float)
            w = (1.0 + fails) / (1.0 + visits) ** self.c.weak_power
        k = int(self.rng.choice(len(nodes), p=w / w.sum()))
        node = int(nodes[k])
        key = obs_key(g, node)
        why.update(
            {
                "graph_steps": round(float(d[k]), 1),
                "tries_before": stats.tries.get(key, 0),
                "fails_before": stats.fails.get(key, 0),
                "visits": stats.visits.get(key, 0),
                "weight": round(float(w[k] / w.mean()), 3),
                "observation": list(key),
            }
        )
        return Choice(node, why)
