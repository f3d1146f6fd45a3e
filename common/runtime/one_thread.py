"""Several nodes on one thread, in lockstep: the one-process placement (deploy/closed_loop.py).

The nodes are the services' own (their ports, stages and Outputs, common/runtime/ticks.py),
sharing one Zenoh session and a LocalBus that is ``alone`` (nothing leaves the process),
and the pilot and the gateway still talk over real UDP on the loopback. What differs is
only who calls the stages: instead of a loop per node that waits for its inputs, this
calls the stages of one tick in ``common.dataflow.LOCKSTEP_ORDER``, in which every input
of a stage is already there when the stage runs. An input that is not (a stage that would
wait) is a bug of that order, and raises.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from common.dataflow import EDGES
from common.runtime.node import Node
from common.runtime.ticks import Retry, Ticker


class OneThread:
    def __init__(self, nodes: Mapping[str, Node], order: Sequence[tuple[str, int]]) -> None:
        missing = sorted({name for name, _ in order} - set(nodes))
        if missing:
            raise ValueError(f"the order names services not given: {', '.join(missing)}")
        self.nodes = dict(nodes)
        self.tickers: dict[str, Ticker] = {}
        for name, node in self.nodes.items():
            plan = node.tick_plan()
            if plan is None:
                raise ValueError(f"{name} is not a ticked node")
            self.tickers[name] = Ticker(node, plan)
            node.set_state("active")
        self.order = [(self.tickers[name], name, i) for name, i in order]
        last: dict[str, int] = {}
        for name, i in order:
            last[name] = i
        self._ends = {(name, i) for name, i in last.items()}
        for name, ticker in self.tickers.items():
            declared = {i for n, i in order if n == name}
            if declared != set(range(len(ticker.stages))):
                raise ValueError(f"the order runs stages {sorted(declared)} of {name}, "
                                 f"which has {len(ticker.stages)}")  # fmt: skip
        self._check_order()

    def _check_order(self) -> None:
        """Every delay-0 input of a stage is produced by a stage before it in the order."""
        made: set[str] = set()
        for ticker, name, i in self.order:
            for port in ticker.stages[i].ports:
                if EDGES[port.name].delay == 0 and port.name not in made:
                    raise ValueError(
                        f"{name} stage {i} reads {port.name!r} of this tick before any "
                        "stage of the order makes it"
                    )
            made.update(ticker.stages[i].outputs)

    def tick(self) -> None:
        """One lockstep tick of every node."""
        begun: set[str] = set()
        for ticker, name, i in self.order:
            if name not in begun:
                begun.add(name)
                if not ticker.begin():
                    raise RuntimeError(f"{name} did not tick (no input, or paused)")
            try:
                ticker.stage(i)
            except Retry as exc:
                raise RuntimeError(
                    f"{name} stage {i} at tick {ticker.node.tick}: an input was missing"
                ) from exc
            if (name, i) in self._ends:
                ticker.end()
