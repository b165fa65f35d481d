"""The guidance service (``pingnav serve``): PING and NavCog's rules for a navigation app.

The phone localizes and speaks; the service decides what to say, learns each user's
dynamics over many walks and keeps that profile between them. Modules: :mod:`.config`
(the service's settings), :mod:`.db` (the SQLAlchemy schema, Alembic migrations in
``migrations/``), :mod:`.auth` (bearer tokens, stored hashed), :mod:`.protocol` (the
stream's messages and their validation), :mod:`.guide` (one session's policy, driven like
the engine's :class:`~pingnav.engine.walk.GuidedWalk` with the phone's estimates),
:mod:`.batcher` (decisions of concurrent PING sessions served together), :mod:`.app`
(the FastAPI app), :mod:`.client` (the reference client) and :mod:`.cli` (``serve``,
``client``).
"""
