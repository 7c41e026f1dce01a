"""``volmap run``'s checks of what the run measured against what ``volmap solve`` and ``volmap
map`` accept: at a skip, whether the skipped point is now seen from too few stations; at the
end, whether the session as measured can be solved (review 2, finding 14; review 4, finding 2:
a stop skipped at three stations left a point seen from two, and the run said "finished")."""

from __future__ import annotations

from pathlib import Path

from app.adjustment.prune import MIN_STATIONS_PER_POINT


def stop_point(key: str) -> tuple[str, str]:
    """(station, point) of a stop key ``S1/P1-01@T2:1`` (station/point@offset:repeat)."""
    station, _, rest = key.partition("/")
    return station, rest.rpartition(":")[0] or rest


def thin_after_skip(plan, ids, records: list[dict], key: str) -> str:
    """The warning for the technician's skip of ``key`` ("" if none): the stop's point is now
    seen from fewer than :data:`~app.adjustment.prune.MIN_STATIONS_PER_POINT` of the plan's
    stations, though the plan had it seen from enough (a plan measuring a point from fewer on
    purpose is ``volmap plan check``'s to judge). ``records``: the journal so far (the skip of
    ``key`` need not be in it yet). Readings with angles position a point from one station:
    no warning then."""
    from app.journal import completed_keys

    if any(isinstance(r.get("hz"), int | float) for r in records if r.get("type") == "reading"):
        return ""
    stations = list(ids or [s.id for s in plan.stations])
    _, point = stop_point(key)
    skipped = (completed_keys(records) - completed_keys(records, include_skipped=False)) | {key}
    repeats = range(1, plan.measure.repeats + 1)
    seen = [s for s in stations if any(f"{s}/{point}:{r}" not in skipped for r in repeats)]
    if len(stations) < MIN_STATIONS_PER_POINT or len(seen) >= MIN_STATIONS_PER_POINT:
        return ""
    return (
        f"with this skip point {point} is seen from {len(seen)} of the plan's "
        f"{len(stations)} stations ({', '.join(seen) or 'none'}); a point needs at least "
        f"{MIN_STATIONS_PER_POINT}: volmap solve and volmap map will leave it out (the map "
        "has one point less)"
    )


def judge_session(session: Path, plan, *, skipped: bool) -> tuple[str, int, list[str]]:
    """Whether ``volmap solve`` would refuse the session as measured, as it checks it.

    The checks: dead-path segments of a single reading left out (their dead path absorbs the
    reading), points seen from too few stations left out
    (:func:`app.adjustment.prune.leave_out_thin_points`, as solve and map leave them out), the
    counts of the rest (:func:`app.adjustment.checks.check_counts`) and the adjustment itself
    (its rank: a geometry the segments no longer determine). Judged where faults or resumes
    split a station's readings into several segments, or where stops were skipped or deferred
    (``skipped``), of a network that passes the counts as planned (:func:`planned_solvable`):
    a run without either measured the plan's own network, which ``volmap plan check`` judges
    (a plan may measure one station a session on purpose).

    Returns
    -------
    why : str
        Why solve would refuse ("" if it would not, or if not judged).
    single : int
        Segments of a single reading left out.
    left_out : list of str
        The notes of the points solve and map would leave out (empty if not judged).
    """
    from app.adjustment.checks import check_counts
    from app.adjustment.network import NetworkError
    from app.adjustment.prune import leave_out_thin_points
    from app.adjustment.solve import SolveOptions, adjust, drop_single_reading_segments
    from app.session import session_to_table

    relative = plan.measure.distance == "relative"
    table = session_to_table(session)
    measured = table.to_network(relative=relative)
    net, lone = drop_single_reading_segments(measured)
    split = relative and net.n_segments != net.n_stations
    if not split and not skipped:
        return "", len(lone), []  # the plan's own network: plan check's to judge
    if not planned_solvable(plan, table, relative, skipped):
        return "", len(lone), []  # unsolvable as planned (e.g. one station a session)
    net, left_out = leave_out_thin_points(net)
    try:  # solvable as planned: do the splits and skips leave it solvable?
        check_counts(net)
        adjust(
            net,
            SolveOptions(
                sigma_offset=plan.measure.sigma_offset_mm,
                sigma_ppm=plan.measure.sigma_ppm,
                reject=False,
            ),
        )
    except NetworkError as exc:
        return str(exc), len(lone), _points(left_out)
    return "", len(lone), _points(left_out)


def planned_solvable(plan, table, relative: bool, skipped: bool) -> bool:
    """Whether the network the plan measures passes the counts: with stops skipped or
    deferred, the plan's own readings (:func:`procedures.predict.solvability`, what ``volmap
    plan check`` says: the session lacks the skipped ones); else the session's readings with
    the segments merged into one per station (no splits)."""
    import dataclasses

    from app.adjustment.checks import check_counts
    from app.adjustment.network import NetworkError

    if skipped:
        from procedures.predict import solvability

        return solvability(plan).solvable
    whole = table.frame.assign(segment=table.frame["station"])  # no splits: as planned
    try:
        check_counts(dataclasses.replace(table, frame=whole).to_network(relative=relative))
    except NetworkError:
        return False
    return True


def _points(notes: list[str]) -> list[str]:
    """The notes of the points left out (not of the segments of a single reading, which the
    finished line counts)."""
    return [n for n in notes if n.startswith("left out: point")]
