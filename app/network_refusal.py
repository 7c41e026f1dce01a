"""A network refusal (:class:`app.adjustment.NetworkError`) as a one-line input error located
where the user can find the reading: file, line and column of a measurement table (CSV), or,
for a session (HDF5, which has no lines), the session and the reading's station, dead-path
segment and point (review 4, finding 2: "skip.h5, line 358" named a line of no file)."""

from __future__ import annotations

from app.errors import InputError

LEFT_OUT_SHOWN = 5
"""Points named in a refusal after points were left out (the rest are counted)."""


def network_input_error(
    exc, net, where: str, is_session: bool, left_out: list[str] | tuple = ()
) -> InputError:
    """The :class:`InputError` for ``exc`` raised on ``net`` (the network that was checked),
    read from ``where``; ``left_out``: the notes of the points left out of ``net`` before
    (:func:`app.adjustment.prune.leave_out_thin_points`), summarized after the message."""
    message = str(exc)
    points = [
        n.split("point ", 1)[1].split(" is seen", 1)[0]
        for n in left_out
        if n.startswith("left out: point ")
    ]
    if points:
        shown = ", ".join(points[:LEFT_OUT_SHOWN]) + (
            f" and {len(points) - LEFT_OUT_SHOWN} more" if len(points) > LEFT_OUT_SHOWN else ""
        )
        message += (
            f"; left out before: {len(points)} point(s) seen from fewer than 3 stations ({shown})"
        )
    i = exc.observation
    if i is None:
        return InputError(message, path=where, column=None if is_session else exc.column)
    if not is_session:
        return InputError(message, path=where, line=int(net.obs_rows[i]), column=exc.column)
    segment = net.obs_segment[i]
    station = net.station_ids[net.segment_station[segment]]
    return InputError(
        f"{message} (first at the reading of station {station}, segment "
        f"{net.segment_ids[segment]}, point {net.point_ids[net.obs_point[i]]})",
        path=where,
    )


def is_hdf5(path: str) -> bool:
    """True if ``path`` starts with the HDF5 signature (a session, which has no lines)."""
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except (OSError, TypeError, ValueError):
        return False
