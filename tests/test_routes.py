"""Routes on small hand-made maps against hand-computed lengths and turn sequences."""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import pytest
from mapkit import l_corridor, make_plan, two_floors, zigzag

from pingnav.building.graph import CorridorGraph
from pingnav.building.model import LinkKind
from pingnav.building.route import TurnKind, classify_turn, describe, plan_route
from pingnav.errors import MapError, NodeNotFound, NoRoute, RouteError


def test_l_corridor_length_and_left_turn() -> None:
    r = plan_route(l_corridor(), "a", "c")
    assert r.length_m == pytest.approx(15.0)
    assert r.nodes == ("a", "b", "c")
    assert [(t.kind, t.direction) for t in r.turns] == [(TurnKind.TURN, "left")]
    assert r.turns[0].at_m == pytest.approx(10.0)
    assert r.turns[0].angle_deg == pytest.approx(90.0)
    assert r.floors == (1,)


def test_reverse_route_turns_right() -> None:
    r = plan_route(l_corridor(), "c", "a")
    assert [(t.kind, t.direction, round(t.at_m, 6)) for t in r.turns] == [
        (TurnKind.TURN, "right", 5.0)
    ]


def test_every_turn_class_in_order() -> None:
    r = plan_route(zigzag(), "s", "v4")
    got = [(t.kind, t.direction, round(t.angle_deg, 6)) for t in r.turns]
    assert got == [
        (TurnKind.SLIGHT, "right", -40.0),
        (TurnKind.TURN, "right", -90.0),
        (TurnKind.BIG, "left", 135.0),
        (TurnKind.UTURN, "left", 170.0),
    ]
    assert [t.at_m for t in r.turns] == pytest.approx([10.0, 20.0, 30.0, 40.0])
    assert r.length_m == pytest.approx(50.0)


@pytest.mark.parametrize(
    ("angle", "kind"),
    [
        (0, "straight"),
        (22.5, "straight"),
        (22.6, "slight"),
        (-60, "slight"),
        (61, "turn"),
        (-120, "turn"),
        (121, "big"),
        (150, "big"),
        (151, "uturn"),
        (-180, "uturn"),
    ],
)
def test_turn_class_boundaries(angle: float, kind: str) -> None:
    assert classify_turn(angle).value == kind


def test_small_bends_merge_into_one_turn() -> None:
    # three 30-degree bends 1 m apart make one 90-degree turn
    pts = [(0.0, 0.0), (10.0, 0.0)]
    h = 0.0
    for _ in range(3):
        h += math.radians(30)
        pts.append((pts[-1][0] + math.cos(h), pts[-1][1] + math.sin(h)))
    pts.append((pts[-1][0], pts[-1][1] + 10.0))
    nodes = [(f"n{i}", x, y, 1) for i, (x, y) in enumerate(pts)]
    plan = make_plan(nodes, [(f"n{i}", f"n{i + 1}") for i in range(len(pts) - 1)])
    r = plan_route(plan, "n0", f"n{len(pts) - 1}")
    assert len(r.turns) == 1
    assert r.turns[0].kind is TurnKind.TURN
    assert r.turns[0].angle_deg == pytest.approx(90.0)


def test_floor_change_by_elevator() -> None:
    r = plan_route(two_floors(), "a", "g")
    assert r.floors == (1, 2)
    assert r.length_m == pytest.approx(18.0)
    assert [(fc.via, fc.from_floor, fc.to_floor, fc.at_m) for fc in r.floor_changes] == [
        (LinkKind.ELEVATOR, 1, 2, 10.0)
    ]
    # no turn is read across the floor change
    assert r.turns == ()
    assert any("elevator to floor 2" in line for line in describe(r))


def test_landmark_and_point_ends() -> None:
    plan = two_floors()
    r = plan_route(plan, "2,0,1", "front desk")
    assert r.start.x == pytest.approx(2.0) and r.start.link == "a-e1"
    assert r.length_m == pytest.approx(8.0 + 8.0)
    assert r.goal.node == "g"


def test_point_ends_on_the_same_link() -> None:
    r = plan_route(l_corridor(), "2,0.5,1", "7,0,1")
    assert r.length_m == pytest.approx(5.0)
    assert r.turns == ()
    assert r.nodes == ("@start", "@goal")
    r2 = plan_route(l_corridor(), "2,0", "10,3")  # single floor: x,y is enough
    assert r2.length_m == pytest.approx(8.0 + 3.0)


def test_waypoints_follow_turns() -> None:
    r = plan_route(l_corridor(), "a", "c")
    wp = [(round(w.at_m, 6), w.reason) for w in r.waypoints]
    assert wp == [(12.0, "after turn left"), (15.0, "destination")]
    w = r.waypoints[0]
    assert (w.x, w.y) == pytest.approx((10.0, 2.0))
    assert w.heading_rad == pytest.approx(math.pi / 2)


def test_pose_at_walks_the_polyline() -> None:
    r = plan_route(l_corridor(), "a", "c")
    x, y, f, h = r.pose_at(12.5)
    assert (x, y, f) == (pytest.approx(10.0), pytest.approx(2.5), 1)
    assert h == pytest.approx(math.pi / 2)


def test_json_has_documented_keys() -> None:
    j = plan_route(two_floors(), "a", "g").to_json()
    assert {"length_m", "floors", "nodes", "turns"} <= set(j)
    assert j["nodes"] == ["a", "e1", "e2", "g"]
    assert j["floors"] == [1, 2]


def test_astar_agrees_with_dijkstra_on_default_building() -> None:
    from pingnav.building.default import default_building

    plan = default_building()
    graph = CorridorGraph(plan)
    ids = sorted(plan.nodes)
    rng = np.random.default_rng(7)
    for _ in range(40):
        a, b = rng.choice(ids, size=2, replace=False)
        path = graph.shortest_path(str(a), str(b))
        cost = sum(
            graph.graph.edges[u, v]["cost"]
            for u, v in zip(path.nodes, path.nodes[1:], strict=False)
        )
        assert cost == pytest.approx(nx.dijkstra_path_length(graph.graph, a, b, weight="cost"))


def test_unknown_end_names_itself() -> None:
    with pytest.raises(NodeNotFound, match="'nowhere'"):
        plan_route(l_corridor(), "a", "nowhere")


def test_point_inside_wall_is_refused() -> None:
    with pytest.raises(RouteError, match=r"'5,4,1' is inside a wall"):
        plan_route(l_corridor(), "a", "5,4,1")


def test_point_on_unknown_floor_is_refused() -> None:
    with pytest.raises(RouteError, match="floor 7, which the map does not have"):
        plan_route(two_floors(), "a", "1,0,7")


def test_floor_with_no_connector() -> None:
    plan = make_plan(
        [("a", 0, 0, 1), ("b", 10, 0, 1), ("c", 0, 0, 2), ("d", 10, 0, 2)],
        [("a", "b"), ("c", "d")],
        require_connected=False,
    )
    with pytest.raises(NoRoute, match="floor 1 has no elevator, escalator or stairs"):
        plan_route(plan, "a", "d")


def test_disconnected_graph_is_refused() -> None:
    with pytest.raises(MapError, match="disconnected: 2 parts"):
        make_plan(
            [("a", 0, 0, 1), ("b", 10, 0, 1), ("c", 0, 20, 1), ("d", 10, 20, 1)],
            [("a", "b"), ("c", "d")],
        )


def test_astar_agrees_with_dijkstra_on_the_cmu_map(cmu_dir: object) -> None:
    from pingnav.building.hulop import load_hulop

    plan = load_hulop(cmu_dir)  # type: ignore[arg-type]
    graph = CorridorGraph(plan)
    ids = sorted(plan.nodes)
    rng = np.random.default_rng(11)
    crossed = 0
    for _ in range(30):
        a, b = (str(v) for v in rng.choice(ids, size=2, replace=False))
        path = graph.shortest_path(a, b)
        cost = sum(graph.graph.edges[u, v]["cost"] for u, v in itertools.pairwise(path.nodes))
        assert cost == pytest.approx(nx.dijkstra_path_length(graph.graph, a, b, weight="cost"))
        crossed += plan.nodes[a].floor != plan.nodes[b].floor
    assert crossed > 10
