"""Migration 0003: a database of alarm rows (one per occurrence) becomes one of conditions with episodes."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, inspect, text

from server.db.migrate import alembic_config

HEARTBEAT = 0x8130
"""The condition that flapped: drive A (node 2) on the right bus, session 1."""
T0 = "2026-03-01 09:00:0"
# (id, session, code, node, severity, raised, cleared, acknowledged): as 0002 stored them, one per occurrence.
ROWS = [
    (1, 1, HEARTBEAT, 2, "critical", T0 + "0", T0 + "1", T0 + "2"),  # closed before the flapping: stays apart
    (2, 1, HEARTBEAT, 2, "warning", T0 + "3", T0 + "4", None),
    (3, 1, HEARTBEAT, 2, "critical", T0 + "5", T0 + "6", None),
    (4, 1, HEARTBEAT, 2, "info", T0 + "7", None, None),  # raised now: the folded condition is raised
    (5, 1, HEARTBEAT, 3, "warning", T0 + "8", None, None),  # other node
    (6, 2, HEARTBEAT, 2, "warning", T0 + "8", None, None),  # other session
    (7, 1, 0x4310, 2, "warning", T0 + "9", T0 + "9", T0 + "9"),  # other code, closed
]


def _database_at_0002_with_flaps(tmp_path: Path) -> tuple[Engine, Config]:
    engine = create_engine(f"sqlite:///{(tmp_path / 'cowalk.db').as_posix()}")
    config = alembic_config(engine)
    command.upgrade(config, "0002")
    with engine.begin() as connection:
        for row in ROWS:
            connection.execute(
                text(
                    "INSERT INTO alarms (id, source, session_id, code, node, bus, text, severity, raised_at, "
                    "cleared_at, acknowledged_at) VALUES (:id, 'device', :session, :code, :node, 'right', "
                    "'drive A silent', :severity, :raised, :cleared, :acknowledged)"
                ),
                dict(
                    zip(
                        ("id", "session", "code", "node", "severity", "raised", "cleared", "acknowledged"),
                        row,
                        strict=True,
                    )
                ),
            )
    return engine, config


def test_upgrading_folds_duplicate_open_rows_into_one_condition_with_their_count_and_episodes(
    tmp_path: Path,
) -> None:
    engine, config = _database_at_0002_with_flaps(tmp_path)
    command.upgrade(config, "0003")
    with engine.connect() as connection:
        alarms = {
            row.id: row
            for row in connection.execute(
                text(
                    "SELECT id, count, severity, raised_at, last_seen_at, cleared_at, acknowledged_at "
                    "FROM alarms"
                )
            )
        }
        episodes = connection.execute(
            text("SELECT alarm_id, raised_at, cleared_at FROM alarm_episodes ORDER BY id")
        ).all()
    open_duplicates = [row for row in ROWS if row[0] in (2, 3, 4)]
    keeper = min(row[0] for row in open_duplicates)
    assert sorted(alarms) == sorted({row[0] for row in ROWS} - {row[0] for row in open_duplicates} | {keeper})
    folded = alarms[keeper]
    assert folded.count == len(open_duplicates)
    assert folded.severity == "critical"  # the worst of warning, critical, info
    assert str(folded.raised_at).startswith(min(row[5] for row in open_duplicates))
    assert str(folded.last_seen_at).startswith(max(row[5] for row in open_duplicates))
    assert folded.cleared_at is None  # one of them is raised now
    assert folded.acknowledged_at is None
    for other in (1, 5, 6, 7):
        assert alarms[other].count == 1
        assert str(alarms[other].last_seen_at) == str(alarms[other].raised_at)
    assert [(e.alarm_id, str(e.raised_at)[:19]) for e in episodes if e.alarm_id == keeper] == [
        (keeper, row[5]) for row in open_duplicates
    ]
    assert len(episodes) == len(ROWS)
    engine.dispose()


def test_a_folded_condition_is_cleared_or_acknowledged_only_if_all_its_rows_were_and_downgrading_drops_it(
    tmp_path: Path,
) -> None:
    engine = create_engine(f"sqlite:///{(tmp_path / 'cowalk.db').as_posix()}")
    config = alembic_config(engine)
    command.upgrade(config, "0002")
    # Code 1: two rows cleared, neither acknowledged. Code 2: two rows acknowledged (by users 7, then 8),
    # neither cleared. (id, code, raised, cleared, acknowledged, by)
    rows = [
        (1, 1, T0 + "0", T0 + "1", None, None),
        (2, 1, T0 + "2", T0 + "3", None, None),
        (3, 2, T0 + "0", None, T0 + "4", 7),
        (4, 2, T0 + "1", None, T0 + "6", 8),
    ]
    with engine.begin() as connection:
        for row_id, code, raised, cleared, acknowledged, by in rows:
            connection.execute(
                text(
                    "INSERT INTO alarms (id, source, code, text, severity, raised_at, cleared_at, "
                    "acknowledged_at, acknowledged_by_id) VALUES (:id, 'server', :code, 'link silent', "
                    "'critical', :raised, :cleared, :ack, :by)"
                ),
                {
                    "id": row_id,
                    "code": code,
                    "raised": raised,
                    "cleared": cleared,
                    "ack": acknowledged,
                    "by": by,
                },
            )
    command.upgrade(config, "0003")
    with engine.connect() as connection:
        folded = connection.execute(
            text("SELECT id, count, cleared_at, acknowledged_at, acknowledged_by_id FROM alarms ORDER BY id")
        ).all()
    assert [(r.id, r.count, r.cleared_at and str(r.cleared_at)[:19]) for r in folded] == [
        (1, 2, T0 + "3"),  # cleared when the newer row was
        (3, 2, None),
    ]
    assert folded[0].acknowledged_at is None
    assert (str(folded[1].acknowledged_at)[:19], folded[1].acknowledged_by_id) == (T0 + "6", 8)
    command.downgrade(config, "0002")
    columns = {column["name"] for column in inspect(engine).get_columns("alarms")}
    assert {"count", "last_seen_at"}.isdisjoint(columns) and "cleared_at" in columns
    assert "alarm_episodes" not in inspect(engine).get_table_names()
    engine.dispose()
