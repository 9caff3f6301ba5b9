"""Fleet admission without a bus: craft met a budget's slice a turn, their samples held in order and never
lost, bounded, and a craft's first sample taken within a turn's budget."""

from __future__ import annotations

from nutmon.service.nodes.admission import Admission


class FakeNode:
    """The effects Admission asks for, recorded; meeting a craft costs `cost` s of a fake clock."""

    def __init__(self, cost: float = 0.002, refuse: frozenset[str] = frozenset()) -> None:
        self.now = 0.0
        self.cost = cost
        self.refuse = refuse
        self.served: set[str] = set()
        self.started: set[str] = set()
        self.delivered: list[tuple[str, bytes]] = []
        self.forgotten: list[str] = []

    def clock(self) -> float:
        return self.now

    def meet(self, craft: str, configs: list[bytes]) -> bool:
        self.now += self.cost
        if craft in self.refuse:
            return False
        self.served.add(craft)
        return True

    def deliver(self, craft: str, payload: bytes) -> None:
        self.delivered.append((craft, payload))
        if craft in self.served:
            self.started.add(craft)

    def admission(
        self, max_waiting: int = 100, hold_samples: int = 1000, hold_total: int = 10_000
    ) -> Admission:
        return Admission(
            max_waiting,
            hold_samples,
            hold_total,
            budget=0.005,
            meet=self.meet,
            deliver=self.deliver,
            started=lambda craft: craft in self.started,
            forget=self.forgotten.append,
            clock=self.clock,
        )


def test_a_fleet_met_at_once_is_met_a_budgets_slice_a_turn_and_no_sample_is_lost_or_reordered() -> None:
    node = FakeNode(cost=0.002)
    adm = node.admission()
    adm.start_turn()
    crafts = [f"c{i}" for i in range(20)]
    for c in crafts:
        adm.offer_config(c, b"config")
    met_in_first_turn = len(node.served)
    assert 1 <= met_in_first_turn <= 3 and adm.met_this_turn == met_in_first_turn  # 5 ms at 2 ms a craft
    for k in range(5):  # samples of every craft arrive while most wait
        for c in crafts:
            assert adm.hold(c, f"{c}-{k}".encode()) or c in node.served
    turns = 1
    while adm.busy:
        node.now += 0.1  # another loop turn
        adm.start_turn()
        adm.meet_some(at_least_one=True)
        turns += 1
    assert node.served == set(crafts) and turns > 5 and adm.most_met_in_a_turn <= 3
    for c in crafts:
        mine = [p for craft, p in node.delivered if craft == c]
        held = [f"{c}-{k}".encode() for k in range(5)]
        assert mine == held[-len(mine) :], c  # in order; those taken directly came after the met ones
    assert adm.held_count == 0 and not adm.held


def test_the_first_sample_of_a_met_craft_waits_for_a_turns_budget_behind_any_held() -> None:
    node = FakeNode(cost=0.0)
    adm = node.admission()
    adm.start_turn()
    adm.offer_config("a", b"config")
    assert node.served == {"a"}
    node.now = adm.deadline  # the budget is spent
    assert adm.hold("a", b"first")  # greeting: waits
    assert adm.hold("a", b"second")  # behind it, in order
    assert adm.busy
    node.now += 1.0
    adm.start_turn()
    adm.meet_some()
    assert node.delivered == [("a", b"first"), ("a", b"second")]
    assert not adm.hold("a", b"third")  # served: taken by the caller at once


def test_past_the_bounds_the_oldest_waiting_craft_is_met_at_once_and_a_pushed_out_one_is_delivered() -> None:
    node = FakeNode(cost=1.0)  # one meeting spends a turn
    adm = node.admission(max_waiting=2, hold_samples=3, hold_total=100)
    adm.deadline = -1.0  # the turn's budget is spent: everything waits
    adm.offer_config("a", b"config")
    adm.offer_config("b", b"config")
    for k in range(2):
        assert adm.hold("a", f"a{k}".encode())
    adm.offer_config("c", b"config")  # a third waiting craft pushes out the oldest, "a"
    assert node.forgotten == ["a"] and [p for c, p in node.delivered if c == "a"] == [b"a0", b"a1"]
    for k in range(3):  # "b" reaches hold_samples: met now, whatever the budget
        adm.hold("b", f"b{k}".encode())
    assert "b" in node.served and [p for c, p in node.delivered if c == "b"] == [b"b0", b"b1", b"b2"]


def test_a_craft_whose_configuration_is_unusable_is_forgotten_and_its_samples_go_to_the_core() -> None:
    node = FakeNode(refuse=frozenset({"bad"}))
    adm = node.admission()
    adm.deadline = -1.0
    adm.offer_config("bad", b"nonsense")
    adm.hold("bad", b"s0")
    adm.deadline = 1e9
    adm.meet_some()
    assert node.forgotten == ["bad"] and node.delivered == [("bad", b"s0")] and not adm.busy


def test_samples_held_while_a_configuration_is_asked_for_keep_the_newest_and_are_released_in_order() -> None:
    node = FakeNode()
    adm = node.admission(hold_samples=3)
    for k in range(5):
        adm.hold_asked("x", f"x{k}".encode())
    assert adm.held_count == 3
    adm.release("x")
    assert node.delivered == [("x", b"x2"), ("x", b"x3"), ("x", b"x4")] and adm.held_count == 0
