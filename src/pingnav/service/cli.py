"""``pingnav serve`` and ``pingnav client``: the guidance service and its reference client."""

from __future__ import annotations

import asyncio
import json

import click


@click.command()
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on.")
@click.option("--port", default=8000, show_default=True, type=int, help="Port to listen on.")
@click.option(
    "--db",
    "db_url",
    default="",
    help="SQLAlchemy URL of the state database (e.g. postgresql+psycopg://user@host/pingnav); "
    "default: a SQLite file in $PINGNAV_DATA or the platform's user data folder.",
)
@click.option(
    "--map", "maps", multiple=True, help="A map to load at start (as `pingnav route` reads)."
)
@click.option(
    "--experts",
    type=click.Choice(["quick", "full", "none"]),
    default="quick",
    show_default=True,
    help="PING's pretrained experts: the quick or full demo's (trained once, cached), or none.",
)
@click.option(
    "--cohort-users", default=0, type=int, help="Cohort users of the experts (0: as --experts)."
)
@click.option(
    "--expert-updates", default=0, type=int, help="SGD updates per expert (0: as --experts)."
)
@click.option(
    "--mpc-candidates", default=0, type=int, help="PING planner candidates (0: as --experts)."
)
@click.option(
    "--decision-budget-ms",
    default=100.0,
    show_default=True,
    type=click.FloatRange(min=0.0),
    help="A PING decision not done this long after its estimate arrived gives NavCog's "
    "choice of the moment instead (0: no budget).",
)
@click.option(
    "--await-updates",
    is_flag=True,
    help="A PING session's next decision waits for its model update (decisions as in the "
    "simulations); default: it decides with the model as it was until the update is done.",
)
def serve(
    host: str,
    port: int,
    db_url: str,
    maps: tuple[str, ...],
    experts: str,
    cohort_users: int,
    expert_updates: int,
    mpc_candidates: int,
    decision_budget_ms: float,
    await_updates: bool,
) -> None:
    """Run the guidance service (OpenAPI page at /docs, live view at /live)."""
    import uvicorn

    from pingnav.service.app import create_app
    from pingnav.service.config import ServiceConfig

    cfg = ServiceConfig(
        db_url=db_url,
        maps=maps,
        experts=experts,
        cohort_users=cohort_users,
        expert_updates=expert_updates,
        mpc_candidates=mpc_candidates,
        decision_budget_ms=decision_budget_ms,
        await_updates=await_updates,
    )
    app = create_app(cfg, say=lambda s: click.echo(s, err=True))
    click.echo(f"pingnav service on http://{host}:{port} (docs /docs, live view /live)", err=True)
    uvicorn.run(app, host=host, port=port, log_level="warning", ws_max_size=1 << 20)


@click.group()
def client() -> None:
    """The reference client of the guidance service."""


@client.command("replay")
@click.option("--url", required=True, help="The service, e.g. http://127.0.0.1:8000.")
@click.option("--route", "route_name", default="route1", show_default=True)
@click.option("--seed", default=0, show_default=True, type=int, help="Walker k uses seed + k.")
@click.option("--policy", type=click.Choice(["ping", "navcog"]), default="ping", show_default=True)
@click.option("--walkers", default=1, show_default=True, type=int, help="Walks at once.")
@click.option("--token", default=None, help="A user's token (default: a new user per walker).")
@click.option("--realtime", is_flag=True, help="Send estimates at the wall clock's 2 Hz.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list, one object per walker.")
def replay(
    url: str,
    route_name: str,
    seed: int,
    policy: str,
    walkers: int,
    token: str | None,
    realtime: bool,
    as_json: bool,
) -> None:
    """Simulated walkers walk ROUTE guided by the service; print each walk's metrics."""
    from pingnav.service.client import replay_many

    url = url.rstrip("/")
    walks = asyncio.run(
        replay_many(url, route_name, seed, policy, walkers, token=token, realtime=realtime)
    )
    if as_json:
        click.echo(
            json.dumps(
                [{k: v for k, v in w.items() if k != "instructions"} for w in walks], indent=2
            )
        )
        return
    for k, w in enumerate(walks):
        click.echo(
            f"walker {k} (seed {seed + k}): {'arrived' if w['arrived'] else 'did not arrive'} "
            f"in {w['duration_s']:.1f} s, {w['n_instructions']} instructions, "
            f"on path {w['on_path_fraction']:.0%} (session {w['session']})"
        )
