"""The site's index: one SQLite file (WAL mode) through sqlite-utils.

Tables: `sites`, `episodes`, and the tables later parts fill: `goals`, `missions`, `models`,
`graph_builds`. WAL lets the actor write while the learner reads; a busy timeout lets
several processes share the file.
"""

from __future__ import annotations

import json
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

import sqlite_utils

from memory.site import SiteError

EPISODE_KINDS = ("explore", "practice", "patrol", "delivery", "navigate", "import")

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
        {"id": int, "name": str, "kind": str, "spec": str, "created_at": str, "status": str},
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


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


class Index:
    def __init__(self, path: str | Path):
        try:
            conn = sqlite3.connect(str(path), timeout=30.0)
            self.db = sqlite_utils.Database(conn)
            self.db.enable_wal()
            self._ensure_schema()
        except sqlite3.DatabaseError as e:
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
        self, status: str | None = "saved", kind: str | None = None, outcome: str | None = None
    ) -> list[dict]:
        where, args = [], []
        for col, val in (("status", status), ("kind", kind), ("outcome", outcome)):
            if val is not None:
                where.append(f"{col} = ?")
                args.append(val)
        return list(
            self.db["episodes"].rows_where(" and ".join(where) or None, args, order_by="id")
        )
