"""What ``volmap run --resume --drop-damaged`` measures again, and says, about the damaged
journal lines it dropped (review 2, finding 23; app/journal.py keeps their bytes and journals
them; docs/session-format.md, "Damage")."""

from __future__ import annotations


def measure_damaged(plan, ids, records: list[dict], completed: set[str]) -> dict[str, str]:
    """Stops a resume measures again because of damaged journal lines dropped: key -> why.

    A stop whose reading was in a damaged line has none left and is measured like any stop
    left. Measured again besides, though a reading of them is in the journal, unless one was
    taken after the line was dropped (a resume killed before it got there is made good by the
    next): the stops a ``damaged`` event names (:func:`app.journal.damaged_keys`: the record
    may have been a second reading, a ``redo``'s), and a stop ``redo`` asked to measure again
    whose new reading is missing. With relative distances a station left with a single stop
    would measure it alone in a new dead-path segment, where it carries nothing: the next stop
    of that station in the plan (else the previous) is measured again with it."""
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
    out = {k: why[k] for k in planned if k in why and k in read and k in completed}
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


def journal_damaged(journal, lost: dict[str, str], console) -> None:
    """Journal and show what a resume that dropped damaged lines does about them."""
    for event in journal.dropped:
        console.print(f"dropped damaged journal line {event['line']} ({event['bytes']} bytes, "
                      f"sha256 {event['sha256'][:16]}…): its bytes stay in the journal, a copy "
                      f"in {event['copy']}", markup=False, highlight=False)
    for key, why in lost.items():
        journal.append({"type": "event", "kind": "remeasure", "key": key,
                        "message": f"stop {key} measured again: {why}"})
    if lost:
        console.print(f"measuring again {len(lost)} stop{'' if len(lost) == 1 else 's'} of the "
                      "damaged lines: "
                      + ", ".join(lost), markup=False, highlight=False)
