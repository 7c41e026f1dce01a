"""Leave out the points a network cannot position: a point seen from fewer than 3 stations
(and by no angle) has no position of its own in a distance-only network (3 unknowns, eq. 1),
so ``volmap solve`` and ``volmap map`` adjust the network without it and say so, instead of
refusing every reading (review 4, finding 2: a stop skipped at three stations made a session of
537 readings unsolvable). The counts of the rest are still checked
(:func:`app.adjustment.checks.check_counts`): too little left is still a refusal."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .network import DISTANCE, Network
from .solve import drop_single_reading_segments

MIN_STATIONS_PER_POINT = 3
"""Stations a point needs when no angle observes it (3 coordinates from distances)."""


def thin_points(net: Network) -> np.ndarray:
    """Indices of the points seen from fewer than :data:`MIN_STATIONS_PER_POINT` distinct
    stations and by no angle observation."""
    width = net.n_stations
    seen = np.zeros((net.n_points, max(width, 1)), dtype=bool)
    seen[net.obs_point, net.obs_station] = True
    angles = np.bincount(net.obs_point[net.obs_kind != DISTANCE], minlength=net.n_points)
    return np.flatnonzero((seen.sum(axis=1) < MIN_STATIONS_PER_POINT) & (angles == 0))


def without_points(net: Network, drop: np.ndarray) -> Network:
    """The network without the points where ``drop`` (bool, shape (n,)) is True and their
    observations (points re-indexed; stations and segments kept)."""
    drop = np.asarray(drop, dtype=bool)
    reduced = net.subset(~drop[net.obs_point])
    new_index = np.cumsum(~drop) - 1
    return replace(
        reduced,
        point_ids=[p for p, d in zip(net.point_ids, drop, strict=True) if not d],
        nominal=net.nominal[~drop],
        obs_point=new_index[reduced.obs_point],
    )


def leave_out_thin_points(net: Network) -> tuple[Network, list[str]]:
    """The network without the points it cannot position, and one note per point left out.

    Repeated until nothing changes: leaving out a point can leave a dead-path segment with a
    single reading (left out too: :func:`~app.adjustment.solve.drop_single_reading_segments`),
    which can leave another point with too few stations. Segments left without observations
    are removed. A network with no thin point is returned as it is, with no note.

    Returns
    -------
    net : Network
    notes : list of str
        ``left out: point P1-01@T2 is seen from 2 stations (S4, S5), a point needs at least 3:
        its 2 readings are not used (S4/P1-01@T2, S5/P1-01@T2)``, and the notes of the segments
        of a single reading this left.
    """
    work, notes, changed = net, [], False
    while True:
        reduced, segment_notes = drop_single_reading_segments(work)
        few = thin_points(reduced)
        if not len(few):
            if changed:
                work, notes = reduced, notes + segment_notes
            break
        changed = True
        notes += segment_notes
        for i in few:
            notes.append(_note(reduced, int(i)))
        drop = np.zeros(reduced.n_points, dtype=bool)
        drop[few] = True
        work = without_points(reduced, drop)
        empty = np.bincount(work.obs_segment, minlength=work.n_segments) == 0
        if empty.any():
            work = work.without_segments(empty)
    return (work, notes) if changed else (net, [])


def _note(net: Network, i: int) -> str:
    mine = net.obs_point == i
    stations = [net.station_ids[k] for k in np.unique(net.obs_station[mine])]
    rows = np.unique(net.obs_rows[mine])
    specs = sorted({f"{net.station_ids[k]}/{net.point_ids[i]}" for k in net.obs_station[mine]})
    shown = ", ".join(specs)  # one per station: fewer than MIN_STATIONS_PER_POINT
    seen = f"{len(stations)} station" + ("" if len(stations) == 1 else "s")
    return (
        f"left out: point {net.point_ids[i]} is seen from {seen}"
        + (f" ({', '.join(stations)})" if stations else "")
        + f", a point needs at least {MIN_STATIONS_PER_POINT}: its {len(rows)} reading"
        + (" is" if len(rows) == 1 else "s are")
        + " not used"
        + (f" ({shown})" if specs else "")
    )
