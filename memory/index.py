"""The site's index: one SQLite file (WAL mode) through sqlite-utils.

Tables: `sites`, `episodes`, `goals` (named photos of destinations), `missions` and
`mission_runs`, `models`, `graph_builds`. WAL lets the actor write while the learner reads; a busy timeout lets
several processes share the file.
"""

from __future__ import annotations

import json
import sqlite3
import time
from datetime import UTC, datetime
from pathlib import Path

import sqlite_utils

from memory.site import SiteError

EPISODE_KINDS = ("explore", "practice", "patrol", "delivery", "navigate", "import")
TRIP_KINDS = ("practice", "patrol", "delivery", "navigate")  # the episodes ViNG drove

_SCHEMA = {
    "sites": (
        {
            "id": int,
            "name": str,
            "created_at": str,
            "place": str,
            "seed": int,
            "robot": str,
            "image_width": int,
            "image_height": int,
            "fps": float,
            "info": str,
        },
        "id",
    ),
    "episodes": (
        {
            "id": int,
            "kind": str,
            "place": str,
            "seed": int,
            "conditions": str,
            "driver": str,
            "started_at": str,
            "ended_at": str,
            "steps": int,
            "duration_s": float,
            "path_length": float,
            "collisions": int,
            "outcome": str,
            "status": str,
            "dataset_episode": int,
            "dataset_version": int,
            "goal_id": int,
            "mission_id": int,
            "model_id": str,
            "graph_id": str,
            "recording": str,
            "info": str,
        },
        "id",
    ),
    "goals": (
        {
            "id": int,
            "name": str,
            "created_at": str,
            "image_png": bytes,
            "width": int,
            "height": int,
            "node_id": int,
            "source": str,
        },
        "id",
    ),
    "missions": (
        {
            "id": int,
            "name": str,
            "kind": str,
            "spec": str,
            "created_at": str,
            "status": str,
            "clock": str,
            "path": str,
        },
        "id",
    ),
    "mission_runs": (
        {
            "id": int,
            "mission_id": int,
            "scheduled_for": str,
            "started_at": str,
            "ended_at": str,
            "status": str,
            "goals": int,
            "reached": int,
            "report": str,
            "info": str,
        },
        "id",
    ),
    "models": (
        {
            "id": str,
            "created_at": str,
            "parent": str,
            "path": str,
            "config": str,
            "metrics": str,
            "promoted": int,
            "decision": str,
        },
        "id",
    ),
    "edge_failures": (
        {
            "id": int,
            "u_episode": int,
            "u_frame": int,
            "v_episode": int,
            "v_frame": int,
            "failures": int,
            "updated_at": str,
        },
        "id",
    ),
    "learner": (
        {"id": int, "pid": int, "state": str, "updated_at": str, "info": str},
        "id",
    ),
    "graph_builds": (
        {
            "id": str,
            "created_at": str,
            "model_id": str,
            "path": str,
            "nodes": int,
            "edges": int,
            "components": int,
            "info": str,
        },
        "id",
    ),
}


def conditions_of(row) -> dict:
    """An episode row's conditions (sim: hour and season), {} where it has none."""
    c = json.loads(row["conditions"] or "null")
    return c if isinstance(c, dict) else {}


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


class Index:
    def __init__(self, path: str | Path):
        # switching a new file to WAL does not wait on SQLite's busy timeout: a reader that
        # opens the index just as another process creates it is told "locked", and tries again
        for attempt in range(20):
            try:
                conn = sqlite3.connect(str(path), timeout=30.0)
                self.db = sqlite_utils.Database(conn)
                self.db.enable_wal()
                self._ensure_schema()
                return
            except sqlite3.DatabaseError as e:
                if "locked" in str(e) and attempt < 19:
                    conn.close()
                    time.sleep(0.25)
                    continue
                raise SiteError(f"index {path} is not a readable SQLite database ({e})") from None

    def _ensure_schema(self) -> None:
        for name, (cols, pk) in _SCHEMA.items():
            table = self.db[name]
            if not table.exists():
                table.create(cols, pk=pk, if_not_exists=True)
            else:  # a newer ving may add columns to an older site
                have = set(table.columns_dict)
                for col, typ in cols.items():
                    if col not in have:
                        table.add_column(col, typ)
        self.db["episodes"].create_index(["status", "kind"], if_not_exists=True)

    def close(self) -> None:
        self.db.close()

    # sites ------------------------------------------------------------------------------
    def site(self) -> dict | None:
        rows = list(self.db["sites"].rows_where(order_by="id", limit=1))
        return rows[0] if rows else None

    def set_site(self, **row) -> dict:
        existing = self.site()
        if existing is None:
            self.db["sites"].insert({"created_at": now(), **row})
        return self.site()

    # episodes ---------------------------------------------------------------------------
    def add_episode(self, row: dict) -> int:
        row = {k: json.dumps(v) if isinstance(v, dict | list) else v for k, v in row.items()}
        return int(self.db["episodes"].insert(row).last_pk)

    def update_episode(self, episode_id: int, **values) -> None:
        values = {k: json.dumps(v) if isinstance(v, dict | list) else v for k, v in values.items()}
        self.db["episodes"].update(episode_id, values)

    def delete_episode(self, episode_id: int) -> None:
        self.db["episodes"].delete(episode_id)

    def episode(self, episode_id: int) -> dict | None:
        try:
            return self.db["episodes"].get(episode_id)
        except sqlite_utils.db.NotFoundError:
            return None

    def episodes(
        self,
        status: str | None = "saved",
        kind: str | None = None,
        outcome: str | None = None,
        mission: int | None = None,
        since: str | None = None,
        until: str | None = None,
    ) -> list[dict]:
        """Episodes by status, kind, outcome, mission id; `since`/`until` compare with the
        start time as ISO text (a date "2026-12-14" or a full time)."""
        where, args = [], []
        for col, val in (
            ("status", status),
            ("kind", kind),
            ("outcome", outcome),
            ("mission_id", mission),
        ):
            if val is not None:
                where.append(f"{col} = ?")
                args.append(val)
        if since is not None:
            where.append("started_at >= ?")
            args.append(since)
        if until is not None:  # a bare date includes that whole day
            where.append("started_at < ?")
            args.append(until + ("T99" if len(until) == 10 else ""))
        return list(
            self.db["episodes"].rows_where(" and ".join(where) or None, args, order_by="id")
        )

    # goals ------------------------------------------------------------------------------
    def add_goal(self, **row) -> int:
        if self.goal(row["name"]) is not None:
            raise SiteError(f"a goal named '{row['name']}' exists already (remove it first)")
        return int(self.db["goals"].insert({"created_at": now(), **row}).last_pk)

    def goal(self, name: str) -> dict | None:
        rows = list(self.db["goals"].rows_where("name = ?", [name], limit=1))
        return rows[0] if rows else None

    def goals(self) -> list[dict]:
        return list(self.db["goals"].rows_where(order_by="id"))

    def remove_goal(self, name: str) -> bool:
        row = self.goal(name)
        if row is None:
            return False
        self.db["goals"].delete(row["id"])
        return True

    def promoted_model(self) -> dict | None:
        """The newest promoted checkpoint's row of `models`. `created_at` is stamped to the
        second, and a checkpoint's id after its second is a hash: of two rows of one second
        the one written last (SQLite's rowid) is the newer. By id, a fast finetune promoted
        in the second its start was adopted lost to the start half the time."""
        rows = list(
            self.db["models"].rows_where(
                "promoted = 1", order_by="created_at desc, rowid desc", limit=1
            )
        )
        return rows[0] if rows else None

    # experience: failed edges, the learner's state --------------------------------------
    def add_edge_failure(self, u: tuple, v: tuple) -> int:
        """One more failure of the edge between observations u and v (dataset episode, frame)."""
        where = "u_episode = ? and u_frame = ? and v_episode = ? and v_frame = ?"
        args = [int(u[0]), int(u[1]), int(v[0]), int(v[1])]
        rows = list(self.db["edge_failures"].rows_where(where, args, limit=1))
        if rows:
            n = rows[0]["failures"] + 1
            self.db["edge_failures"].update(rows[0]["id"], {"failures": n, "updated_at": now()})
            return n
        self.db["edge_failures"].insert(
            {
                "u_episode": args[0],
                "u_frame": args[1],
                "v_episode": args[2],
                "v_frame": args[3],
                "failures": 1,
                "updated_at": now(),
            }
        )
        return 1

    def edge_failures(self) -> list[dict]:
        return [
            {
                "u": (r["u_episode"], r["u_frame"]),
                "v": (r["v_episode"], r["v_frame"]),
                "failures": r["failures"],
            }
            for r in self.db["edge_failures"].rows
        ]

    def set_learner(self, **values) -> None:
        values = {k: json.dumps(v) if isinstance(v, dict | list) else v for k, v in values.items()}
        self.db["learner"].upsert({"id": 1, "updated_at": now(), **values}, pk="id")

    def learner(self) -> dict | None:
        try:
            row = self.db["learner"].get(1)
        except sqlite_utils.db.NotFoundError:
            return None
        return {**row, "info": json.loads(row["info"] or "{}")}

    # missions ---------------------------------------------------------------------------
    def mission(self, name: str) -> dict | None:
        rows = list(self.db["missions"].rows_where("name = ?", [name], limit=1))
        return rows[0] if rows else None

    def missions(self) -> list[dict]:
        return list(self.db["missions"].rows_where(order_by="id"))

    def upsert_mission(self, name: str, **values) -> dict:
        values = {k: json.dumps(v) if isinstance(v, dict | list) else v for k, v in values.items()}
        row = self.mission(name)
        if row is None:
            self.db["missions"].insert({"name": name, "created_at": now(), **values})
        else:
            self.db["missions"].update(row["id"], values)
        return self.mission(name)

    def add_mission_run(self, **row) -> int:
        row = {k: json.dumps(v) if isinstance(v, dict | list) else v for k, v in row.items()}
        return int(self.db["mission_runs"].insert(row).last_pk)

    def update_mission_run(self, run_id: int, **values) -> None:
        values = {k: json.dumps(v) if isinstance(v, dict | list) else v for k, v in values.items()}
        self.db["mission_runs"].update(run_id, values)

    def mission_runs(self, mission_id: int) -> list[dict]:
        return list(
            self.db["mission_runs"].rows_where("mission_id = ?", [mission_id], order_by="id")
        )
