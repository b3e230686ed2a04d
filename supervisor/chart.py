"""A small Stateflow-like chart engine: the chart is data, the behaviour is named.

States have a parent (hierarchy), optional ``entry``/``during``/``exit``
actions, and an ``initial`` child for composite states.  Transitions have a
source, a target, and any of: an event name, a guard name, a temporal guard
``after_s`` (seconds since the source was entered), and a ``cause`` recorded in
the transition log.  A transition whose source is a composite state applies to
all of its descendants (e.g. Operating --estop--> Recovery).

Guards and actions are *names* resolved on a context object (``guard_<name>``,
``action_<name>`` methods), so the table can be printed, drawn (Mermaid, from
this same data) and tested without running anything.

Semantics per ``step(t, events)``: at most one transition fires per step
(like a Stateflow chart with one super-step); transitions are tried from the
innermost active state outward, in table order, so a child's own transitions
win over its ancestors' unless the ancestor's is listed with ``priority``
(failsafes are, so an e-stop always wins).  Exit actions run innermost first,
then entry actions outermost first; then the new active leaf's ``during``.

This engine was kept over python-statemachine's ``StateChart`` (measured in
``hil.bench.chart``, which builds the library's chart from the same data and
checks that both agree): a tick costs about 1-2 us here against 70-170 us there
and a firing event 3 us against 140 us; the time is an explicit input here,
while the library's delays and timeouts run on the wall clock; and priority
transitions and "at most one transition per step" are one field and the rule
here but emulations there (SCXML: the innermost state wins, run to completion).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True, slots=True)
class StateSpec:
    name: str
    parent: str | None = None
    initial: str | None = None
    entry: str | None = None
    during: str | None = None
    exit: str | None = None
    doc: str = ""


@dataclass(frozen=True, slots=True)
class TransitionSpec:
    source: str
    target: str
    event: str | None = None
    guard: str | None = None
    after_s: float | None = None
    cause: str = ""
    priority: bool = False

    def label(self) -> str:
        parts = []
        if self.event:
            parts.append(self.event)
        if self.after_s is not None:
            parts.append(f"after({self.after_s:g} s)")
        if self.guard:
            parts.append(f"[{self.guard}]")
        return " ".join(parts) or self.cause


# A transition as ``Chart.step`` tries it: the spec, its event, its after_s, its guard's method name.
_Candidate = tuple[TransitionSpec, str | None, float | None, str | None]


@dataclass(frozen=True, slots=True)
class TransitionRecord:
    t: float
    source: str
    target: str
    cause: str


@dataclass
class Chart:
    states: tuple[StateSpec, ...]
    transitions: tuple[TransitionSpec, ...]
    initial: str
    active: str = ""  # the active leaf; "" until ``start``, when the chart is in no state
    entered_at: dict[str, float] = field(default_factory=dict)
    _by_name: dict[str, StateSpec] = field(default_factory=dict)
    _lineages: dict[str, list[str]] = field(default_factory=dict)
    _by_source: dict[str, list[TransitionSpec]] = field(default_factory=dict)
    _priority: list[TransitionSpec] = field(default_factory=list)
    # Per active leaf: the transitions ``step`` tries, in the order it tries them (see ``_candidates``).
    _candidates_by_leaf: dict[str, tuple[_Candidate, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._by_name = {s.name: s for s in self.states}
        for tr in self.transitions:
            if tr.priority:
                self._priority.append(tr)
            else:
                self._by_source.setdefault(tr.source, []).append(tr)
        for s in self.states:
            if s.parent is not None and s.parent not in self._by_name:
                raise ValueError(f"state {s.name}: unknown parent {s.parent}")
        for tr in self.transitions:
            for end in (tr.source, tr.target):
                if end not in self._by_name:
                    raise ValueError(f"transition {tr.source}->{tr.target}: unknown state {end}")

    def lineage(self, name: str) -> list[str]:
        """[name, parent, grandparent, ...] (computed once per state: the chart is static)."""
        cached = self._lineages.get(name)
        if cached is not None:
            return cached
        out = []
        cur: str | None = name
        while cur is not None:
            out.append(cur)
            cur = self._by_name[cur].parent
        self._lineages[name] = out
        return out

    def _leaf(self, name: str) -> str:
        spec = self._by_name[name]
        while spec.initial is not None:
            spec = self._by_name[spec.initial]
        return spec.name

    def active_lineage(self) -> list[str]:
        """The active leaf and its ancestors; [] before ``start`` (a ground station's command can
        come in before the chart's first step)."""
        return self.lineage(self.active) if self.active else []

    def in_state(self, name: str) -> bool:
        """Whether ``name`` is the active leaf or one of its ancestors (False before ``start``)."""
        return name in self.active_lineage()

    def available_events(self) -> list[str]:
        """The events some transition of the active lineage listens to (guards not evaluated)."""
        lineage = self.active_lineage()
        out: list[str] = []
        for tr in self.transitions:
            if tr.event is not None and tr.source in lineage and tr.event not in out:
                out.append(tr.event)
        return out

    def start(self, t: float, ctx: Any) -> None:
        leaf = self._leaf(self.initial)
        for name in reversed(self.lineage(leaf)):
            self._enter(name, t, ctx)
        self.active = leaf

    def _run(self, ctx: Any, action: str | None, t: float) -> None:
        if action:
            getattr(ctx, f"action_{action}")(t)

    def _enter(self, name: str, t: float, ctx: Any) -> None:
        self.entered_at[name] = t
        self._run(ctx, self._by_name[name].entry, t)

    def time_in(self, name: str, t: float) -> float:
        return t - self.entered_at.get(name, t)

    def _candidates(self, leaf: str) -> tuple[_Candidate, ...]:
        """The transitions that can fire while ``leaf`` is active, in the order ``step`` tries them:
        the priority transitions of any active ancestor (in table order; not one whose target is
        itself active), then each state's own from the leaf outward, in table order.  Each comes
        with its event, its ``after_s`` and its guard's method name.  Computed once per leaf (the
        chart is static)."""
        cached = self._candidates_by_leaf.get(leaf)
        if cached is not None:
            return cached
        lineage = self.lineage(leaf)
        ordered = [tr for tr in self._priority if tr.source in lineage and tr.target not in lineage]
        for name in lineage:
            ordered.extend(self._by_source.get(name, ()))
        out = tuple(
            (tr, tr.event, tr.after_s, None if tr.guard is None else f"guard_{tr.guard}") for tr in ordered
        )
        self._candidates_by_leaf[leaf] = out
        return out

    def step(self, t: float, events: frozenset[str], ctx: Any) -> TransitionRecord | None:
        chosen: TransitionSpec | None = None
        for tr, event, after_s, guard in self._candidates(self.active):  # the first enabled one fires
            if event is not None and event not in events:
                continue
            if after_s is not None and self.time_in(tr.source, t) < after_s:
                continue
            if guard is not None and not getattr(ctx, guard)(t):
                continue
            chosen = tr
            break
        record = None
        if chosen is not None:
            record = self._fire(chosen, t, ctx)
        self._run(ctx, self._by_name[self.active].during, t)
        return record

    def _fire(self, tr: TransitionSpec, t: float, ctx: Any) -> TransitionRecord:
        source_leaf = self.active
        target_leaf = self._leaf(tr.target)
        old = self.lineage(source_leaf)
        new = self.lineage(target_leaf)
        # The transition's domain: the innermost state that is a proper ancestor of both its source and
        # its target (external semantics: source and target themselves are exited and entered again).
        target_ancestors = self.lineage(tr.target)[1:]
        common = next((n for n in self.lineage(tr.source)[1:] if n in target_ancestors), None)
        for name in old:
            if name == common:
                break
            self._run(ctx, self._by_name[name].exit, t)
        entering = []
        for name in new:
            if name == common:
                break
            entering.append(name)
        for name in reversed(entering):
            self._enter(name, t, ctx)
        self.active = target_leaf
        return TransitionRecord(t, source_leaf, target_leaf, tr.cause or tr.label())

    def to_mermaid(self) -> str:
        """A Mermaid stateDiagram-v2 of the chart, from the same data the engine runs."""
        lines = ["stateDiagram-v2"]
        children: dict[str | None, list[StateSpec]] = {}
        for s in self.states:
            children.setdefault(s.parent, []).append(s)

        def emit(parent: str | None, indent: str) -> None:
            for s in children.get(parent, []):
                if s.name in children:
                    lines.append(f"{indent}state {s.name} {{")
                    if s.initial:
                        lines.append(f"{indent}    [*] --> {s.initial}")
                    emit(s.name, indent + "    ")
                    lines.append(f"{indent}}}")
                else:
                    lines.append(f"{indent}{s.name}")  # declared where it belongs, also without transitions
        emit(None, "    ")
        lines.append(f"    [*] --> {self.initial}")
        for tr in self.transitions:
            lines.append(f"    {tr.source} --> {tr.target}: {tr.label()}")
        return "\n".join(lines) + "\n"
