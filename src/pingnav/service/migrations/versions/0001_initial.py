"""The first schema: users, maps, sessions, session events, profiles.

Revision ID: 0001
Revises:
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "users",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("token_sha256", sa.String(64), nullable=False),
        sa.Column("created_s", sa.Float, nullable=False),
    )
    op.create_index("ix_users_token_sha256", "users", ["token_sha256"], unique=True)
    op.create_table(
        "maps",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("owner_id", sa.String(32), sa.ForeignKey("users.id"), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("files_json", sa.Text, nullable=False),
        sa.Column("created_s", sa.Float, nullable=False),
    )
    op.create_index("ix_maps_owner_id", "maps", ["owner_id"])
    op.create_table(
        "sessions",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("user_id", sa.String(32), sa.ForeignKey("users.id"), nullable=False),
        sa.Column("map_id", sa.String(32), nullable=False),
        sa.Column("start", sa.String(200), nullable=False),
        sa.Column("goal", sa.String(200), nullable=False),
        sa.Column("policy", sa.String(16), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("route_json", sa.Text, nullable=False),
        sa.Column("last_t_s", sa.Float, nullable=False),
        sa.Column("walked_s", sa.Float, nullable=False),
        sa.Column("created_s", sa.Float, nullable=False),
    )
    op.create_index("ix_sessions_user_id", "sessions", ["user_id"])
    op.create_table(
        "session_events",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("session_id", sa.String(32), sa.ForeignKey("sessions.id"), nullable=False),
        sa.Column("t_s", sa.Float, nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("payload_json", sa.Text, nullable=False),
    )
    op.create_index("ix_session_events_session_id", "session_events", ["session_id"])
    op.create_table(
        "profiles",
        sa.Column("user_id", sa.String(32), sa.ForeignKey("users.id"), primary_key=True),
        sa.Column("model_npz", sa.LargeBinary, nullable=True),
        sa.Column("walks", sa.Integer, nullable=False),
        sa.Column("walk_s", sa.Float, nullable=False),
        sa.Column("updates", sa.Integer, nullable=False),
        sa.Column("rejected", sa.Integer, nullable=False),
        sa.Column("history_json", sa.Text, nullable=False),
        sa.Column("updated_s", sa.Float, nullable=False),
    )


def downgrade() -> None:
    for t in ("profiles", "session_events", "sessions", "maps", "users"):
        op.drop_table(t)
