"""Our table-driven chart (``supervisor.chart``) against python-statemachine's ``StateChart``.

Run ``python -m hil.bench.chart`` (``--json FILE`` also writes the numbers).  Both engines run the
boat's chart, built at run time from ``supervisor.supervisor.STATES`` / ``TRANSITIONS`` (never a
copy of the table), with the same stub context: every ``guard_<name>`` returns a value from a dict,
every ``action_<name>`` does nothing.

Measured (python-statemachine 3.2.2, CPython 3.11.7, 2 cores; the chart as of this commit: 14
states, 38 transitions; each call timed alone with ``time.perf_counter_ns``, timer overhead
0.045 us included; 20 000 ticks, 10 000 firing events, 300 constructions), in microseconds::

    case                                        ours median / p99    StateChart median / p99
    tick, no event, initial leaf (Idle)              0.75 / 1.1             71 / 195
    tick, no event, busiest leaf (InitialHeading)    2.3  / 8.0            169 / 354
    event that fires a transition (arm, disarm)      3.2  / 4.3            140 / 335
    construction (ours: Chart + start;               8.3  / 31            3290 / 28600
      StateChart: class from the table + instance)
    construction, StateChart class built once          --                  877 / 3170
    Supervisor.step, the whole real tick (Idle)      8.1  / 14     (for scale)

(On the earlier 8-state / 10-transition chart: ticks 0.73 / 1.2 us against 76 / 94 us,
event 3.3 against 157 us.)

Verdict: the project keeps its own engine (``supervisor.chart``); python-statemachine stays a
test-only dependency (the ``test`` extra) for the mirror that ``tests/test_chart_diagram.py``
checks against ours.

* Cost: a steady tick costs ~1-2 us in ours against 70-170 us in the StateChart (~75-95x), a
  firing event 3 us against 140 us (~45x).  At 100 Hz the StateChart alone would cost 0.7-1.7 % of
  a core, about 10-20x the whole real ``Supervisor.step`` in Idle (8 us); ours is a tenth of it.
* Time and determinism: ours takes the time explicitly (``step(t, events, ctx)``), so a run on
  lockstep simulated time or a replayed field log is repeatable bit for bit.  python-statemachine
  takes no time input: its delayed events (``send(..., delay=ms)``) and ``contrib.timeout`` run
  on the wall clock (``time.monotonic()``, a sleeping processing loop, a thread per timeout invoke).
  ``after_s`` had to be emulated: ``t`` passed as a keyword argument of ``send`` (the library
  injects it into callbacks) and a condition on the time since the source's entry.
* Priority: the library follows SCXML (the innermost state's transitions win; there is no
  priority flag), so our failsafe priority (an e-stop beats any child transition) needs a
  condition on every transition ("no priority transition of an active ancestor is enabled") and a
  per-tick memo to keep the guard calls the same; in ours it is one field of the table.
* One transition per tick: SCXML runs to completion (eventless transitions chain within one
  macrostep; each ``send`` can fire another transition).  The mirror keeps our "at most one per
  step" only by routing everything through one ``tick`` event carrying our events as arguments.
  Mapped the idiomatic way (our events as library events, guard-only transitions as eventless),
  one ``send("arm")`` with the failsafe guard up and the throttle at neutral took
  Idle -> Armed -> Recovery -> Safe (checked; ours takes Idle -> Recovery, the failsafe having
  priority, and Safe on the next tick), and two events in one tick would fire two transitions.
* Diagram: both export Mermaid (the library also Graphviz via pydot and the dot binary); ours is
  drawn from the table with each transition's event, ``after()`` and guard on its label, while the
  mirror's own diagram would label every transition ``tick`` with an anonymous condition.
* Weight: the library has no dependencies, but it is 1.6 MB / 13 000 lines (an SCXML interpreter,
  an async engine, invoke machinery, error-as-event handling: ``catch_errors_as_events`` is on by
  default for ``StateChart``, so a guard that raises becomes an ``error.execution`` event instead
  of an exception; the mirror turns it off) against ~200 lines of ``supervisor/chart.py``.

Semantic differences found while building the mirror (and how it handles them):

1. Priority transitions: emulated (see above); a priority transition whose target is already
   active is skipped, as in ours.
2. Temporal guards: emulated by ``t`` passed to ``send`` and the time since the source's entry.
3. Run-to-completion vs one transition per step: avoided by the single ``tick`` event.
4. ``during``: not a library concept; run by ``StateChartMirror.step`` after the ``send``.
5. A composite state without ``initial``: ours stays in the composite, the library enters its first
   child; the mirror refuses such a chart (``ValueError``).
6. Validation: the library rejects unreachable and trap states by default; the mirror disables
   those checks (our chart decides what is valid).
7. Self-transitions: both external (exit and entry run) with ``enable_self_transition_entries``.
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from supervisor.chart import Chart, StateSpec, TransitionSpec

TICK_EVENT = "tick"


# ---------------------------------------------------------------------------------------- the stub context
class StubContext:
    """Base of the stub contexts: guards read ``flags``; actions do nothing.

    With ``log`` a list, every guard call and action is appended to it (``("guard", name, t)``,
    ``("action", name, t)``), so two engines can be compared call by call.
    """

    def __init__(self, flags: dict[str, bool] | None = None, log: list[tuple[str, str, float]] | None = None) -> None:
        self.flags: dict[str, bool] = dict(flags or {})
        self.log = log


def _guard_method(name: str) -> Callable[[StubContext, float], bool]:
    def guard(self: StubContext, t: float) -> bool:
        if self.log is not None:
            self.log.append(("guard", name, t))
        return self.flags.get(name, False)

    guard.__name__ = f"guard_{name}"
    return guard


def _action_method(name: str) -> Callable[[StubContext, float], None]:
    def action(self: StubContext, t: float) -> None:
        if self.log is not None:
            self.log.append(("action", name, t))

    action.__name__ = f"action_{name}"
    return action


def guard_names(transitions: Iterable[TransitionSpec]) -> list[str]:
    """Every guard named in the table, in table order, once."""
    return list(dict.fromkeys(tr.guard for tr in transitions if tr.guard))


def event_names(transitions: Iterable[TransitionSpec]) -> list[str]:
    """Every event named in the table, in table order, once."""
    return list(dict.fromkeys(tr.event for tr in transitions if tr.event))


def stub_context_class(states: Iterable[StateSpec], transitions: Iterable[TransitionSpec]) -> type[StubContext]:
    """A StubContext subclass with a real ``guard_<name>`` / ``action_<name>`` method per name in the data."""
    states, transitions = tuple(states), tuple(transitions)
    attrs: dict[str, Any] = {}
    for g in guard_names(transitions):
        attrs[f"guard_{g}"] = _guard_method(g)
    for s in states:
        for a in (s.entry, s.during, s.exit):
            if a:
                attrs[f"action_{a}"] = _action_method(a)
    return type("ChartStubContext", (StubContext,), attrs)


# ---------------------------------------------------------------------------- the python-statemachine mirror
_UNSET: Any = object()


@dataclass
class MirrorModel:
    """The domain model of the mirror: the context, entry times, the active leaf, the per-tick memo."""

    ctx: Any
    entered_at: dict[str, float] = field(default_factory=dict)
    active: str = ""
    lineage: frozenset[str] = frozenset()
    winner: Any = _UNSET  # the priority transition chosen this tick (None: none), computed on first use
    fired: TransitionSpec | None = None
    state: Any = None  # written by python-statemachine (its ``state_field``)


def _lineages(states: tuple[StateSpec, ...]) -> dict[str, tuple[str, ...]]:
    by_name = {s.name: s for s in states}
    out: dict[str, tuple[str, ...]] = {}
    for s in states:
        chain: list[str] = []
        cur: str | None = s.name
        while cur is not None:
            chain.append(cur)
            cur = by_name[cur].parent
        out[s.name] = tuple(chain)
    return out


def build_statechart_class(
    states: Iterable[StateSpec], transitions: Iterable[TransitionSpec], initial: str, name: str = "BoatChartMirror"
) -> type:
    """A python-statemachine ``StateChart`` class equivalent to ``Chart(states, transitions, initial)``.

    Parents become compound states (their ``initial`` child marked initial), every transition is a
    transition on the single event ``tick`` whose condition reproduces ``Chart.step``'s test (event in
    the tick's events, time in the source >= ``after_s``, then the guard) and our priority rule; the
    callbacks receive ``t``, ``events`` and ``model`` by the library's dependency injection.
    """
    from statemachine.io import create_machine_class_from_definition

    states, transitions = tuple(states), tuple(transitions)
    by_name = {s.name: s for s in states}
    children: dict[str | None, list[StateSpec]] = {}
    for s in states:
        children.setdefault(s.parent, []).append(s)
    for s in states:
        if s.name in children and s.initial is None:
            raise ValueError(f"state {s.name} has children but no initial child: python-statemachine would enter its first")
    lineages = _lineages(states)
    priority = [tr for tr in transitions if tr.priority]

    def enabled(tr: TransitionSpec, t: float, events: frozenset[str], model: MirrorModel) -> bool:
        if tr.event is not None and tr.event not in events:
            return False
        if tr.after_s is not None and t - model.entered_at.get(tr.source, t) < tr.after_s:
            return False
        if tr.guard is not None and not getattr(model.ctx, f"guard_{tr.guard}")(t):
            return False
        return True

    def priority_winner(t: float, events: frozenset[str], model: MirrorModel) -> TransitionSpec | None:
        if model.winner is _UNSET:
            model.winner = None
            for p in priority:
                if p.source in model.lineage and p.target not in model.lineage and enabled(p, t, events, model):
                    model.winner = p
                    break
        return model.winner

    def make_cond(tr: TransitionSpec) -> Callable[..., bool]:
        if tr.priority:
            def cond(t: float, events: frozenset[str], model: MirrorModel) -> bool:
                return priority_winner(t, events, model) is tr
        else:
            def cond(t: float, events: frozenset[str], model: MirrorModel) -> bool:
                return priority_winner(t, events, model) is None and enabled(tr, t, events, model)
        return cond

    def make_on(tr: TransitionSpec) -> Callable[..., None]:
        def on(model: MirrorModel) -> None:
            model.fired = tr
        return on

    def make_enter(spec: StateSpec, atomic: bool) -> Callable[..., None]:
        action = f"action_{spec.entry}" if spec.entry else None
        lineage = frozenset(lineages[spec.name])
        state_name = spec.name

        def enter(t: float, model: MirrorModel) -> None:
            model.entered_at[state_name] = t
            if atomic:
                model.active = state_name
                model.lineage = lineage
            if action is not None:
                getattr(model.ctx, action)(t)
        return enter

    def make_exit(spec: StateSpec) -> Callable[..., None]:
        action = f"action_{spec.exit}"

        def exit_(t: float, model: MirrorModel) -> None:
            getattr(model.ctx, action)(t)
        return exit_

    def definition(spec: StateSpec) -> dict[str, Any]:
        parent = by_name[spec.parent] if spec.parent else None
        d: dict[str, Any] = {
            "initial": (parent.initial == spec.name) if parent is not None else (spec.name == initial),
            "enter": make_enter(spec, spec.name not in children),
        }
        if spec.exit:
            d["exit"] = make_exit(spec)
        kids = children.get(spec.name, [])
        if kids:
            d["states"] = {k.name: definition(k) for k in kids}
        own = [tr for tr in transitions if tr.source == spec.name]
        if own:
            d["on"] = {TICK_EVENT: [{"target": tr.target, "cond": make_cond(tr), "on": make_on(tr)} for tr in own]}
        return d

    top: dict[str, Any] = {s.name: definition(s) for s in children.get(None, [])}
    return create_machine_class_from_definition(
        name,
        top,
        validate_disconnected_states=False,
        validate_trap_states=False,
        validate_final_reachability=False,
        catch_errors_as_events=False,
        allow_event_without_transition=True,
        enable_self_transition_entries=True,
    )


class StateChartMirror:
    """A python-statemachine StateChart run like ``supervisor.chart.Chart``: ``step(t, events)`` per tick."""

    def __init__(self, machine_class: type, states: Iterable[StateSpec], ctx: Any, t0: float) -> None:
        self.model = MirrorModel(ctx)
        self._during = {s.name: (f"action_{s.during}" if s.during else None) for s in states}
        self.sm = machine_class(model=self.model, t=t0, events=frozenset())

    @property
    def active(self) -> str:
        """The active leaf, read from the library's own configuration."""
        leaves = [s.id for s in self.sm.configuration if s.is_atomic]
        assert len(leaves) == 1, leaves
        return leaves[0]

    def step(self, t: float, events: frozenset[str]) -> TransitionSpec | None:
        """One tick: at most one transition (the ``tick`` event), then the active leaf's ``during``."""
        m = self.model
        m.winner = _UNSET
        m.fired = None
        self.sm.send(TICK_EVENT, t=t, events=events)
        during = self._during[m.active]
        if during is not None:
            getattr(m.ctx, during)(t)
        return m.fired


def project_chart() -> Chart:
    """The boat's chart, from the data of ``supervisor.supervisor`` as it is now (imported at run time)."""
    import importlib

    sup = importlib.import_module("supervisor.supervisor")
    return Chart(tuple(sup.STATES), tuple(sup.TRANSITIONS), initial=sup.build_chart().initial)


@dataclass
class EnginePair:
    """Both engines on the same chart data, each with its own stub context (same flags)."""

    ours: Chart
    ours_ctx: StubContext
    mirror: StateChartMirror
    mirror_ctx: StubContext

    def step(self, t: float, events: frozenset[str]) -> tuple[tuple[str, str] | None, tuple[str, str] | None]:
        """One tick on both; for each engine (the leaf entered, the cause) if a transition fired, else None."""
        rec = self.ours.step(t, events, self.ours_ctx)
        fired = self.mirror.step(t, events)
        return (
            (rec.target, rec.cause) if rec else None,
            (self.mirror.model.active, fired.cause or fired.label()) if fired else None,
        )

    def set_flags(self, flags: dict[str, bool]) -> None:
        self.ours_ctx.flags = dict(flags)
        self.mirror_ctx.flags = dict(flags)


def make_pair(chart: Chart, flags: dict[str, bool] | None = None, log: bool = False, t0: float = 0.0) -> EnginePair:
    """Start both engines on ``chart``'s data at ``t0``."""
    ctx_cls = stub_context_class(chart.states, chart.transitions)
    ours = Chart(chart.states, chart.transitions, chart.initial)
    ours_ctx = ctx_cls(flags, [] if log else None)
    ours.start(t0, ours_ctx)
    mirror_ctx = ctx_cls(flags, [] if log else None)
    cls = build_statechart_class(chart.states, chart.transitions, chart.initial)
    mirror = StateChartMirror(cls, chart.states, mirror_ctx, t0)
    return EnginePair(ours, ours_ctx, mirror, mirror_ctx)


# ------------------------------------------------------------------------------------------- scenarios
def busiest_leaf(chart: Chart) -> str:
    """The leaf where a tick with no event calls the most guards: the most event-less transitions in its
    lineage, then the most transitions (ties: table order)."""
    leaves = [s.name for s in chart.states if s.initial is None]

    def load(n: str) -> tuple[int, int]:
        mine = [tr for tr in chart.transitions if tr.source in chart.lineage(n)]
        return (sum(1 for tr in mine if tr.event is None), len(mine))

    return max(leaves, key=load)


def _inputs_for(tr: TransitionSpec) -> tuple[frozenset[str], dict[str, bool], float]:
    return (frozenset([tr.event]) if tr.event else frozenset(), {tr.guard: True} if tr.guard else {}, tr.after_s or 0.0)


def path_to(chart: Chart, target_leaf: str, max_depth: int = 8) -> list[TransitionSpec] | None:
    """A shortest list of transitions that takes ``chart`` from its initial leaf to ``target_leaf``,
    each fired alone (its event, its guard true, every other guard false), checked on our engine."""
    start = Chart(chart.states, chart.transitions, chart.initial)
    start_leaf = start._leaf(chart.initial)
    frontier: list[tuple[str, list[TransitionSpec]]] = [(start_leaf, [])]
    seen = {start_leaf}
    for _ in range(max_depth):
        nxt: list[tuple[str, list[TransitionSpec]]] = []
        for leaf, trs in frontier:
            if leaf == target_leaf:
                return trs
            for tr in chart.transitions:
                if tr.source not in start.lineage(leaf):
                    continue
                got = _replay(chart, trs + [tr])
                if got is None or got in seen:
                    continue
                seen.add(got)
                nxt.append((got, trs + [tr]))
        frontier = nxt
    for leaf, trs in frontier:
        if leaf == target_leaf:
            return trs
    return None


def _replay(chart: Chart, trs: list[TransitionSpec]) -> str | None:
    """Fire ``trs`` one per tick on a fresh chart; the leaf reached, or None if one did not fire as asked."""
    c = Chart(chart.states, chart.transitions, chart.initial)
    ctx = stub_context_class(chart.states, chart.transitions)()
    t = 0.0
    c.start(t, ctx)
    for tr in trs:
        events, flags, dt = _inputs_for(tr)
        ctx.flags = flags
        t += dt + 0.01
        rec = c.step(t, events, ctx)
        if rec is None or tr.target not in c.lineage(c.active):
            return None
    return c.active


def drive(pair: EnginePair, trs: list[TransitionSpec], t: float = 0.0) -> float:
    """Fire ``trs`` on both engines; returns the time reached (both must agree)."""
    for tr in trs:
        events, flags, dt = _inputs_for(tr)
        pair.set_flags(flags)
        t += dt + 0.01
        a, b = pair.step(t, events)
        if a is None or a != b:
            raise RuntimeError(f"engines disagree on {tr}: ours {a}, StateChart {b}")
    pair.set_flags({})
    return t


def round_trip(chart: Chart) -> tuple[TransitionSpec, TransitionSpec]:
    """Two transitions, the first from the initial leaf, the second back to it, each fired by inputs
    (preferring event-driven ones: e.g. Idle --arm--> Armed --disarm--> Idle)."""
    c = Chart(chart.states, chart.transitions, chart.initial)
    home = c._leaf(chart.initial)
    candidates = []
    for t1 in chart.transitions:
        if t1.source not in c.lineage(home) or t1.priority:
            continue
        away = _replay(chart, [t1])
        if away is None or away == home:
            continue
        for t2 in chart.transitions:
            if t2.source in c.lineage(away) and _replay(chart, [t1, t2]) == home:
                candidates.append((t1.event is None, t2.event is None, t1.after_s is not None, (t1, t2)))
    if not candidates:
        raise RuntimeError("no round trip from the initial leaf in this chart")
    return min(candidates, key=lambda c_: c_[:3])[3]


# -------------------------------------------------------------------------------------------- measuring
def _stats(samples_ns: list[int]) -> dict[str, float]:
    s = sorted(samples_ns)
    p99 = s[min(len(s) - 1, int(round(0.99 * (len(s) - 1))))]
    return {"median_us": statistics.median(s) / 1e3, "p99_us": p99 / 1e3, "n": len(s)}


def _timer_overhead_ns(n: int) -> float:
    clock = time.perf_counter_ns
    samples = []
    for _ in range(n):
        a = clock()
        samples.append(clock() - a)
    return float(statistics.median(samples))


def _time_ticks(step: Callable[[float, frozenset[str]], Any], n: int, t0: float) -> list[int]:
    clock = time.perf_counter_ns
    empty: frozenset[str] = frozenset()
    out = []
    t = t0
    for _ in range(n):
        t += 0.01
        a = clock()
        step(t, empty)
        out.append(clock() - a)
    return out


def _bench_tick(chart: Chart, leaf: str, n: int) -> dict[str, dict[str, float]]:
    trs = path_to(chart, leaf)
    if trs is None:
        raise RuntimeError(f"leaf {leaf} not reachable by single transitions")
    pair = make_pair(chart)
    t = drive(pair, trs)
    assert pair.ours.active == leaf and pair.mirror.active == leaf
    gc.collect()
    ours = _time_ticks(lambda tt, ev: pair.ours.step(tt, ev, pair.ours_ctx), n, t)
    gc.collect()
    mirror = _time_ticks(pair.mirror.step, n, t)
    if pair.ours.active != leaf or pair.mirror.active != leaf:
        raise RuntimeError(f"a steady tick left {leaf}: ours {pair.ours.active}, StateChart {pair.mirror.active}")
    return {"ours": _stats(ours), "statechart": _stats(mirror)}


def _bench_event(chart: Chart, n: int) -> dict[str, Any]:
    t1, t2 = round_trip(chart)
    pair = make_pair(chart)
    clock = time.perf_counter_ns
    results: dict[str, Any] = {"round_trip": [f"{t1.source} -> {t1.target} ({t1.label()})", f"{t2.source} -> {t2.target} ({t2.label()})"]}
    inputs = [_inputs_for(t1), _inputs_for(t2)]
    flags = {**inputs[0][1], **inputs[1][1]}
    pair.set_flags(flags)
    for engine in ("ours", "statechart"):
        step: Callable[[float, frozenset[str]], Any]
        if engine == "ours":
            step = lambda tt, ev: pair.ours.step(tt, ev, pair.ours_ctx)  # noqa: E731
        else:
            step = pair.mirror.step
        samples = []
        t = 1000.0
        gc.collect()
        for k in range(n):
            events, _, dt = inputs[k % 2]
            t += dt + 0.01
            a = clock()
            fired = step(t, events)
            samples.append(clock() - a)
            if fired is None:
                raise RuntimeError(f"{engine}: step {k} of the round trip did not fire")
        results[engine] = _stats(samples)
    return results


def _bench_construction(chart: Chart, n: int) -> dict[str, dict[str, float]]:
    ctx = stub_context_class(chart.states, chart.transitions)()
    clock = time.perf_counter_ns
    ours, mirror_full, mirror_instance = [], [], []
    cls = build_statechart_class(chart.states, chart.transitions, chart.initial)
    gc.collect()
    for _ in range(n):
        a = clock()
        c = Chart(chart.states, chart.transitions, chart.initial)
        c.start(0.0, ctx)
        ours.append(clock() - a)
    for _ in range(n):
        a = clock()
        k = build_statechart_class(chart.states, chart.transitions, chart.initial)
        StateChartMirror(k, chart.states, ctx, 0.0)
        mirror_full.append(clock() - a)
    for _ in range(n):
        a = clock()
        StateChartMirror(cls, chart.states, ctx, 0.0)
        mirror_instance.append(clock() - a)
    return {"ours": _stats(ours), "statechart": _stats(mirror_full), "statechart_instance_only": _stats(mirror_instance)}


def _bench_supervisor(n: int) -> dict[str, float] | None:
    """The real ``Supervisor.step`` per tick, in its initial state (Idle), sensors fresh: for scale."""
    try:
        from supervisor.mission import LocalPath, LocalWaypoint
        from supervisor.supervisor import Supervisor, SupervisorInputs, SupervisorParams

        sup = Supervisor(SupervisorParams(), LocalPath((LocalWaypoint(100.0, 0.0, 5.0, None),)))
        clock = time.perf_counter_ns
        samples = []
        for k in range(n):
            t = k * 0.01
            i = SupervisorInputs(
                t=t, dt=0.01, events=frozenset(), position=(0.0, 0.0), velocity=(0.0, 0.0), psi=None,
                psi_rate=0.0, psi_rel=0.0, new_fixes=(), throttle_deg=0.0, throttle_rate=0.0, steering_deg=0.0,
                steering_rate=0.0, gps_age_s=0.0, gyro_age_s=0.0, encoder_age_s=0.0, bias_ready=True,
            )
            a = clock()
            out = sup.step(i)
            samples.append(clock() - a)
        stats = _stats(samples)
        stats["state"] = out.state  # type: ignore[assignment]
        return stats
    except Exception as exc:  # optional measurement: the supervisor's API may be changing under us
        return {"error": repr(exc)}  # type: ignore[dict-item]


def evaluate(ticks: int = 20_000, events: int = 10_000, constructions: int = 300, supervisor_ticks: int = 5_000) -> dict[str, Any]:
    """Measure both engines on the project's chart; numbers in microseconds (median and p99)."""
    import statemachine

    chart = project_chart()
    home = chart._leaf(chart.initial)
    busy = busiest_leaf(chart)
    out: dict[str, Any] = {
        "python_statemachine": statemachine.__version__,
        "python": sys.version.split()[0],
        "chart": {"states": len(chart.states), "transitions": len(chart.transitions), "initial_leaf": home, "busiest_leaf": busy},
        "timer_overhead_us": _timer_overhead_ns(max(100, ticks // 10)) / 1e3,
        "tick_initial_leaf": _bench_tick(chart, home, ticks),
        "tick_busiest_leaf": _bench_tick(chart, busy, ticks),
        "event": _bench_event(chart, events),
        "construction": _bench_construction(chart, constructions),
    }
    if supervisor_ticks:
        out["supervisor_step"] = _bench_supervisor(supervisor_ticks)
    return out


def format_table(r: dict[str, Any]) -> str:
    """The numbers of ``evaluate()`` as a plain-text table."""
    def cell(s: dict[str, float] | None) -> str:
        return "--" if not s else f"{s['median_us']:9.2f} / {s['p99_us']:9.2f}"

    ch = r["chart"]
    rows = [
        (f"tick, no event ({ch['initial_leaf']})", r["tick_initial_leaf"]["ours"], r["tick_initial_leaf"]["statechart"]),
        (f"tick, no event ({ch['busiest_leaf']})", r["tick_busiest_leaf"]["ours"], r["tick_busiest_leaf"]["statechart"]),
        ("event that fires a transition", r["event"]["ours"], r["event"]["statechart"]),
        ("construction (chart/class + start)", r["construction"]["ours"], r["construction"]["statechart"]),
        ("construction, class built once", None, r["construction"]["statechart_instance_only"]),
    ]
    lines = [
        f"chart: {ch['states']} states, {ch['transitions']} transitions; python-statemachine {r['python_statemachine']},"
        f" Python {r['python']}; timer overhead {r['timer_overhead_us']:.3f} us (included)",
        f"round trip for events: {'; '.join(r['event']['round_trip'])}",
        "",
        f"{'case':40s} {'ours median / p99 us':>24s}   {'StateChart median / p99 us':>26s}",
    ]
    for name, a, b in rows:
        lines.append(f"{name:40s} {cell(a):>24s}   {cell(b):>26s}")
    sup = r.get("supervisor_step")
    if sup:
        if "error" in sup:
            lines.append(f"Supervisor.step: not measured ({sup['error']})")
        else:
            lines.append(f"{'Supervisor.step (real, ' + str(sup['state']) + ')':40s} {cell(sup):>24s}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.chart", description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20_000)
    ap.add_argument("--events", type=int, default=10_000)
    ap.add_argument("--constructions", type=int, default=300)
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args(argv)
    r = evaluate(args.ticks, args.events, args.constructions)
    print(format_table(r))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(r, f, indent=2)
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("chart", main))
