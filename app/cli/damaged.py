"""What ``volmap run --resume --drop-damaged`` measures again, and says, about the damaged
journal lines it dropped (review 2, finding 23; app/journal.py keeps their bytes and journals
them; docs/session-format.md, "Damage")."""

from __future__ import annotations


def finished_stations(records: list[dict]) -> dict[str, str]:
    """Stations the run has left: station -> why (review 3, finding 1).

    A station is finished when its ``station_end`` is journaled after its last
    ``station_begin``, or when a record of another station (its ``station_begin``,
    ``station_end`` or a reading) follows its last one: the tracker was moved on. Judged on the
    intact records, so a damaged ``station_begin`` or ``station_end`` line still leaves the
    readings to tell. The station of the journal's last record is the one the run is still at
    (unless its ``station_end`` is journaled)."""
    last: dict[str, int] = {}
    began: dict[str, int] = {}
    ended: dict[str, int] = {}
    for r in records:
        station = r.get("station")
        if not isinstance(station, str) or not isinstance(r.get("seq"), int) or r.get(
                "type") not in ("station_begin", "station_end", "reading"):
            continue
        last[station] = r["seq"]
        if r.get("type") == "station_begin":
            began[station] = r["seq"]
        elif r.get("type") == "station_end":
            ended[station] = r["seq"]
    out: dict[str, str] = {}
    for station, seq in last.items():
        later = [s for s, q in last.items() if q > seq]
        if ended.get(station, -1) > began.get(station, -1):
            out[station] = "its station_end is journaled"
        elif later:
            out[station] = f"the run went on to station {max(later, key=last.__getitem__)}"
    return out


def drop_finished(plan, ids, records: list[dict], completed: set[str],
                  finished: dict[str, str]) -> dict[str, str]:
    """Stops left at a finished station that are not measured again: key -> the message of
    their ``not_remeasured`` event, in plan order.

    Measuring them again would send the technician back to a station the tracker has left; the
    new placement would be journaled as that station, one position unknown for two placements
    (review 3, finding 1). A stop of a finished station with neither a reading nor a skip is
    one the unattended policy deferred (and, since the retry at the end of the reflector block,
    :mod:`procedures.engine`, deferred again there), or one whose reading a damaged line held;
    it is dropped, the station keeps its other readings."""
    from procedures.calibration import calibration

    damaged = any(r.get("type") == "event" and r.get("kind") == "damaged" for r in records)
    deferred = deferred_keys(records)
    retried = {r.get("key") for r in records if r.get("kind") == "retry_deferred"}
    kept: dict[str, int] = {}
    for r in records:
        if r.get("type") == "reading" and isinstance(r.get("key"), str):
            kept[r["key"].split("/", 1)[0]] = kept.get(r["key"].split("/", 1)[0], 0) + 1
    out: dict[str, str] = {}
    for m in calibration(plan, ids):
        if m.command != "measure" or m.key in completed:
            continue
        station = m.key.split("/", 1)[0]
        if station not in finished:
            continue
        if m.key in deferred:
            out[m.key] = (f"{m.key} not measured again: deferred after faults"
                          + (", and again when tried before the run left its reflector block"
                             if m.key in retried else "")
                          + f"; station {station} is finished ({finished[station]}; "
                          f"{kept.get(station, 0)} of its readings kept): a new placement of "
                          "the tracker would be another station")
        elif damaged:
            out[m.key] = (f"{m.key} not measured again: station {station} is finished "
                          f"({finished[station]}; {kept.get(station, 0)} of its readings "
                          "kept): its reading was in a damaged journal line")
    return out


def measure_damaged(plan, ids, records: list[dict], completed: set[str],
                    finished: dict[str, str] | None = None) -> dict[str, str]:
    """Stops a resume measures again because of damaged journal lines dropped: key -> why.

    A stop whose reading was in a damaged line has none left and is measured like any stop
    left. Measured again besides, though a reading of them is in the journal, unless one was
    taken after the line was dropped (a resume killed before it got there is made good by the
    next): the stops a ``damaged`` event names (:func:`app.journal.damaged_keys`: the record
    may have been a second reading, a ``redo``'s), and a stop ``redo`` asked to measure again
    whose new reading is missing. With relative distances a station left with a single stop
    would measure it alone in a new dead-path segment, where it carries nothing: the next stop
    of that station in the plan (else the previous) is measured again with it. Stops of a
    ``finished`` station (:func:`finished_stations`) are never measured again: their readings
    are kept (review 3, finding 1)."""
    from procedures.calibration import calibration

    dropped = [r for r in records if r.get("type") == "event" and r.get("kind") == "damaged"]
    if not dropped:
        return {}
    planned = [m.key for m in calibration(plan, ids) if m.command == "measure"]
    read: dict[str, int] = {}  # key -> seq of its last reading
    for r in records:
        if r.get("type") == "reading" and isinstance(r.get("key"), str):
            read[r["key"]] = r["seq"]
    why: dict[str, str] = {}
    for event in dropped:
        for key in event.get("keys", ()):
            if read.get(key, -1) < event["seq"]:
                why.setdefault(key, f"its record in damaged journal line {event['line']}"
                               if event.get("keys_from") == "legible" else
                               f"next to damaged journal line {event['line']}, whose stop is "
                               "not legible")
    for r in records:
        key = r.get("key")
        if r.get("kind") == "redo" and isinstance(key, str) and read.get(key, -1) < r["seq"]:
            why.setdefault(key, "redone, but the new reading is in a damaged journal line")
    finished = finished or {}
    out = {k: why[k] for k in planned if k in why and k in read and k in completed
           and k.split("/", 1)[0] not in finished}
    if plan.measure.distance != "relative":
        return out
    station = {k: k.split("/", 1)[0] for k in planned}
    left: dict[str, list[str]] = {}
    for k in planned:
        if k not in completed or k in out:
            left.setdefault(station[k], []).append(k)
    for sid, keys in left.items():
        if len(keys) != 1:
            continue
        mine = [k for k in planned if station[k] == sid]
        i = mine.index(keys[0])
        partner = next((k for k in mine[i + 1:] + mine[:i][::-1] if k in read and k in
                        completed), None)
        if partner is not None:
            out[partner] = (f"measured with {keys[0]}, the only stop left at station {sid}, so "
                            "that its new dead-path segment holds 2 readings")
    return {k: out[k] for k in planned if k in out}


def deferred_keys(records: list[dict]) -> set[str]:
    """Keys of the stops a ``defer`` event names (the unattended policy passed them over)."""
    return {r["key"] for r in records if r.get("type") == "event" and r.get("kind") == "defer"
            and isinstance(r.get("key"), str)}


def journal_damaged(journal, lost: dict[str, str], console,
                    dropped: dict[str, str] | None = None,
                    deferred: set[str] = frozenset()) -> None:
    """Journal and show what a resume that dropped damaged lines does about them: the stops
    ``lost`` measured again (``remeasure`` events), the stops ``dropped`` at finished stations
    (``not_remeasured`` events, :func:`drop_finished`; ``cause`` "deferred" for those of
    ``deferred``, else "damaged")."""
    for event in journal.dropped:
        console.print(f"dropped damaged journal line {event['line']} ({event['bytes']} bytes, "
                      f"sha256 {event['sha256'][:16]}…): its bytes stay in the journal, a copy "
                      f"in {event['copy']}", markup=False, highlight=False)
    for key, message in (dropped or {}).items():
        journal.append({"type": "event", "kind": "not_remeasured", "key": key,
                        "message": message,
                        "cause": "deferred" if key in deferred else "damaged"})
        console.print(message, markup=False, highlight=False)
    for key, why in lost.items():
        journal.append({"type": "event", "kind": "remeasure", "key": key,
                        "message": f"stop {key} measured again: {why}"})
    if lost:
        console.print(f"measuring again {len(lost)} stop{'' if len(lost) == 1 else 's'} of the "
                      "damaged lines: "
                      + ", ".join(lost), markup=False, highlight=False)
