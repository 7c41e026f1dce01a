"""``volmap import`` and ``volmap export``: measurement table CSV to and from a session file.

See docs/session-format.md. The heavy imports (h5py, pandas) happen inside the commands, so
that registering them keeps ``volmap --help`` fast. Errors are :class:`~app.errors.InputError`:
one line naming the file, exit status 2, nothing written (an existing output is left
byte-identical).
"""

from __future__ import annotations

from pathlib import Path

import click

from app.errors import InputError
from app.paths import check_input, guard_folder, guard_outputs, publish_folder


@click.command("import")
@click.argument("csv_path", metavar="CSV", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", required=True, metavar="SESSION",
              type=click.Path(path_type=Path), help="The session file (HDF5) to write.")
@click.option("--machine", "machine_path", default=None, metavar="MACHINE.toml",
              type=click.Path(path_type=Path),
              help="The machine file of the measured machine, kept in the session (then "
              "`volmap map` needs no --machine and the report shows its name and tolerances).")
@click.option("--force", is_flag=True, help="Replace SESSION if it exists.")
def import_command(csv_path: Path, output: Path, force: bool,
                   machine_path: Path | None = None) -> None:
    """Make a session file from the measurement table CSV (its metadata lines included).

    The CSV is checked as `volmap solve` checks it; the session gets its observations and
    metadata, the machine file given with --machine (checked as `volmap run` checks it), and
    no plan.
    """
    from app.cli.options import refuse_other_machine
    from app.measurements import read_measurements, solvable_network
    from app.session import session_from_table

    inputs = [("", csv_path)] + ([("--machine", machine_path)] if machine_path else [])
    guard_outputs([("", output)], inputs, force=force)
    machine_text, machine = "", None
    if machine_path is not None:
        from procedures.machine import load_machine

        machine = load_machine(machine_path)  # refused in one line before anything is written
        machine_text = machine_path.read_text(encoding="utf-8")
    table = read_measurements(csv_path)
    refuse_other_machine(table.metadata.get("machine", ""), "its '# machine:' line", machine,
                         machine_path, str(csv_path))
    solvable_network(table)  # a session holds only what volmap solve accepts
    session_from_table(table, output, overwrite=force, machine_text=machine_text)
    f = table.frame
    click.echo(f"volmap import: {len(f)} observations ({f['station'].nunique()} stations, "
               f"{f['point'].nunique()} points, {len(table.metadata)} metadata lines"
               + (f", machine file {machine_path}" if machine_path else "")
               + f") -> {output}")  # fmt: skip


@click.command("export")
@click.argument("source", metavar="SESSION-or-MODEL", type=click.Path(path_type=Path))
@click.option("--format", "fmt", type=click.Choice(["csv", "linuxcnc", "sinumerik", "heidenhain",
                                                    "isg", "grid", "fanuc"]),
              default="csv",
              show_default=True,
              help="csv: the session's observations as a measurement table; the others: "
              "compensation tables of the error map (model.json, or a session after volmap map).")
@click.option("-o", "--output", "output", required=True, metavar="FILE-or-DIR",
              type=click.Path(path_type=Path),
              help="The CSV file (csv) or the folder for the compensation files.")
@click.option("--tool-offset", "tool_offset", default=None,
              help="Tool offset the volumetric tables are made for, mm: X,Y,Z (default: the "
              "machine file's [compensation] tool_offset, else 0,0,0).")
@click.option("--kinematics", type=click.Choice(["trivkins", "volmapkins", "matrixkins"]),
              default=None,
              help="--format linuxcnc: trivkins (default; LinuxCNC 2.9 and later: squareness not "
              "compensated, the summary says what it leaves), volmapkins (2.9 and later: "
              "squareness in the matrix of a module built with halcompile, source included) or "
              "matrixkins (2.10 and later).")
@click.option("--scale", type=click.Choice(["table", "matrix"]), default=None,
              help="--format linuxcnc: where each axis's scale error goes: table (default, in "
              "the COMP_FILE tables) or matrix (C_xx, C_yy, C_zz; needs --kinematics "
              "volmapkins or matrixkins).")
@click.option("--tables", "tables", type=click.Choice(["lsq", "lines"]), default=None,
              help="1-D tables (linuxcnc, sinumerik, heidenhain, fanuc): lsq (default: the "
              "values that leave the least volumetric error over the measured range) or lines "
              "(the component values along the reference lines); docs/export-tables.md.")
@click.option("--extrapolation", type=click.Choice(["hold", "model"]), default=None,
              help="Tables, grid and isg beyond the measured range: hold the edge value "
              "(default) or use the model's extrapolation.")
@click.option("--volume", "volume", default=None, metavar="X=LO..HI,...",
              help="The working volume the 1-D tables are fitted over, mm, e.g. "
              "X=200..800,Y=100..900 (axes not given: the measured range; default: the machine "
              "file's [compensation] volume). Inside the travel, LO <= HI.")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="A controller setting of the writer, repeatable, e.g. cec_holds=correction, "
              "axis_names=X=AX1,Y=AX2,Z=AX3, max_points=1000 (sinumerik); generation=tnc640 "
              "(heidenhain); series=30i, detection_unit=0.0001 (fanuc). Unknown keys are "
              "refused; the list per format: docs/export-tables.md.")
@click.option("--machine", "machine_path", metavar="MACHINE.toml", default=None,
              type=click.Path(path_type=Path),
              help="The machine file whose [compensation] table gives the export's options "
              "(default: the session's machine file, if SESSION is a session); flags and --set "
              "override it (docs/export-tables.md).")
@click.option("--force", is_flag=True, help="Replace existing output.")
@click.option("--increment", "increment", is_flag=True,
              help="Write the tables of a map measured with the controller's compensation on "
              "(a re-check) as increments to the tables active then (refused otherwise, exit "
              "2); the files' headers say so (docs/export-tables.md).")
@click.option("--temperature", "temperature", type=click.Choice(["as-measured", "20"]),
              default=None,
              help="The thermal state the tables correct to: 20 (the machine at 20 C, ISO 1) "
              "or as-measured (at its temperature during the run); default: the map's own "
              "basis. 20 of a map not corrected needs the machine temperature recorded and "
              "the machine file's [thermal] expansion_ppm_per_k (docs/export-tables.md).")
@click.option("--baseline", "baseline", metavar="OLD", default=None,
              type=click.Path(path_type=Path),
              help="The compensation active when this map (a re-check, compensation on) was "
              "measured: the files volmap export wrote of it (linuxcnc trivkins, sinumerik) or "
              "the old map they were made from; the tables written are those plus this map's "
              "increments, to load in their place (docs/export-tables.md).")
@click.option("--allow-undetermined", "allow_undetermined", is_flag=True,
              help="Write compensation tables although a component or squareness they hold is "
              "one the error map does not determine (refused otherwise, exit 2); the files' "
              "headers then say so (docs/export-tables.md).")
def export_command(source: Path, fmt: str, output: Path, tool_offset: str | None,
                   kinematics: str | None, scale: str | None, tables: str | None,
                   extrapolation: str | None, settings: tuple[str, ...],
                   machine_path: Path | None, force: bool, volume: str | None = None,
                   allow_undetermined: bool = False, increment: bool = False,
                   temperature: str | None = None, baseline: Path | None = None) -> None:
    """Export SESSION as a measurement table, or an error map as compensation tables."""
    for flag, given_flag in (("--allow-undetermined", allow_undetermined),
                             ("--increment", increment),
                             ("--temperature", temperature is not None),
                             ("--baseline", baseline is not None)):
        if given_flag and fmt == "csv":
            raise InputError(f"{flag} applies to the compensation formats, not --format csv")
    flags = {k: v for k, v in (("kinematics", kinematics), ("scale", scale)) if v is not None}
    if flags and fmt != "linuxcnc":
        raise InputError(f"--{next(iter(flags))} applies to --format linuxcnc only, not "
                         f"--format {fmt}")
    fit = {k: v for k, v in (("tables", tables), ("extrapolation", extrapolation))
           if v is not None}
    if tables is not None and fmt not in ("linuxcnc", "sinumerik", "heidenhain", "fanuc"):
        raise InputError("--tables applies to the 1-D tables (linuxcnc, sinumerik, heidenhain, "
                         f"fanuc), not --format {fmt}")
    if extrapolation is not None and fmt == "csv":
        raise InputError(f"--extrapolation does not apply to --format {fmt}")
    if volume is not None:
        if fmt not in TABLE_FORMATS:
            raise InputError("--volume applies to the 1-D tables (linuxcnc, sinumerik, "
                             f"heidenhain, fanuc), not --format {fmt}")
        fit["volume"] = _volume_flag(volume)
    given: dict[str, tuple[object, str]] = {k: (v, f"--{k}") for k, v in {**flags, **fit}.items()}
    if settings:
        from app.cli.export_options import parse_settings

        if fmt == "csv":
            raise InputError("--set applies to the compensation formats, not --format csv")
        given.update({k: (v, "--set") for k, v in parse_settings(fmt, settings).items()})
    if fmt == "csv" and (machine_path is not None or tool_offset is not None):
        raise InputError(f"--{'machine' if machine_path is not None else 'tool-offset'} applies "
                         "to the compensation formats, not --format csv")
    if tool_offset is not None:
        given["tool_offset"] = (_tool_offset(tool_offset), "--tool-offset")
    if fmt != "csv":
        _export_compensation(source, fmt, output, force, given, machine_path,
                             allow_undetermined, increment, temperature, baseline)
        return
    from app.session import export_csv, read_session

    guard_outputs([("", output)], [("", source)], force=force)
    s = read_session(source)
    export_csv(s, output, overwrite=force)
    click.echo(f"volmap export: {len(s.observations)} observations, {len(s.metadata)} "
               f"metadata lines -> {output}")  # fmt: skip


def _tool_offset(text: str) -> tuple[float, float, float]:
    """``--tool-offset X,Y,Z``: ASCII decimals, finite, within 1 km (app/cells.py)."""
    from app.cells import offset_flag

    return offset_flag(text, "--tool-offset")


#: The options of the 1-D table formats beyond their settings.
TABLE_FORMATS = ("linuxcnc", "sinumerik", "heidenhain", "fanuc")


def _volume_flag(text: str) -> dict[str, tuple[float, float]]:
    """``--volume X=LO..HI,Y=LO..HI,...``: per axis two finite lengths within ±1 km, LO <= HI
    (app/cells.py rules); the travel is checked once the map is read (:func:`_check_volume`).

    Raises
    ------
    InputError
        One line naming the flag, the axis and why.
    """
    import math

    from app.cells import decimal, not_a_number, too_long

    out: dict[str, tuple[float, float]] = {}
    for part in text.split(","):
        axis, sep, rng = part.partition("=")
        axis = axis.strip().upper()
        if not sep or axis not in ("X", "Y", "Z"):
            raise InputError(f"--volume {text}: expected X=LO..HI (any of the axes X, Y, Z, "
                             f"comma-separated, mm), not {part!r}")
        if axis in out:
            raise InputError(f"--volume {text}: axis {axis} given twice")
        ends = rng.split("..")
        if len(ends) != 2:
            raise InputError(f"--volume {text}: {axis}: expected LO..HI (mm), not {rng!r}")
        values = []
        for end in ends:
            value = decimal(end.strip())
            if value is None or not math.isfinite(value):
                raise InputError(f"--volume {text}: {axis}: {not_a_number(end.strip())}")
            if (why := too_long(axis, value)) is not None:
                raise InputError(f"--volume {text}: {why}")
            values.append(value)
        lo, hi = values
        if lo > hi:
            raise InputError(f"--volume {text}: {axis}: min {lo:g} mm is greater than max "
                             f"{hi:g} mm")
        out[axis] = (lo, hi)
    return out


def _check_volume(volume: dict[str, tuple[float, float]], travel, where: str) -> None:
    """Refuse a volume axis that lies wholly outside the map's travel (as the machine file's
    [compensation] volume is refused), naming where the volume came from."""
    for axis, (lo, hi) in volume.items():
        t_lo, t_hi = (float(v) for v in travel[axis])
        if hi < t_lo or lo > t_hi:
            raise InputError(f"{where}: {axis}: {lo:g}..{hi:g} mm lies outside the travel "
                             f"{t_lo:g}..{t_hi:g} mm of axis {axis}")


def _show_volume(volume: dict[str, tuple[float, float]]) -> str:
    return ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in volume.items())


def _machine_config(source: Path, machine_path: Path | None):
    """(the machine file's config, its label): ``--machine``, else the session's own machine
    file; (None, "") when there is none."""
    import tempfile

    from procedures.machine import load_machine

    if machine_path is not None:
        return load_machine(machine_path), str(machine_path)
    with open(source, "rb") as f:
        if f.read(8) != b"\x89HDF\r\n\x1a\n":
            return None, ""
    from app.session import read_session

    text = read_session(source).machine_text
    if not text:
        return None, ""
    label = f"{source} (its machine file)"
    with tempfile.TemporaryDirectory(prefix="volmap-") as folder:
        tmp = Path(folder) / "machine.toml"
        tmp.write_text(text, encoding="utf-8")
        try:
            return load_machine(tmp), label
        except InputError as exc:
            raise InputError(exc.message, label, exc.line, exc.column) from None


def _machine_options(source: Path, fmt: str, machine_path: Path | None, config=None,
                     label: str = "") -> dict[str, tuple[object, str]]:
    """The options the machine file's ``[compensation]`` table gives ``fmt``, each with where
    it came from: ``--machine``, else the session's own machine file, else none (``config``,
    ``label``: :func:`_machine_config`'s, when already read)."""
    if config is None:
        config, label = _machine_config(source, machine_path)
    if config is None:
        return {}
    c = config.compensation
    if c is None:
        return {}

    def where(key: str) -> str:
        line = c.lines.get(key)
        table = "[compensation" + (f".{key.split('.')[0]}]" if "." in key else "]")
        return f"{label}{f', line {line}' if line else ''} {table}"

    out: dict[str, tuple[object, str]] = {}
    common = {"tool_offset": c.tool_offset, "volume": c.volume, "tables": c.tables,
              "extrapolation": c.extrapolation}
    applies = {"tool_offset": True, "volume": fmt in TABLE_FORMATS,
               "tables": fmt in TABLE_FORMATS, "extrapolation": True}
    for key, value in common.items():
        if value is not None:
            out[key] = (value, where(key) + ("" if applies[key] else
                                             f" (not used by --format {fmt})"))
    for key, value in c.formats.get(fmt, {}).items():
        out[key] = (value, where(f"{fmt}.{key}"))
    return out


def _show_option(value: object) -> str:
    if isinstance(value, dict):
        return ",".join(f"{k}={_show_option(v)}" for k, v in value.items())
    if isinstance(value, tuple | list):
        return ", ".join(_show_option(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


#: Why ``--format linuxcnc`` is refused until the joints' backlash is stated (review 2, #37).
BACKLASH_REFUSAL = (
    "--format linuxcnc: state the joints' backlash first: LinuxCNC ignores [JOINT_n] BACKLASH "
    "while a COMP_FILE is loaded (src/emc/motion/control.c, compute_screw_comp), so the tables "
    "must carry it (forward = trim + b/2, reverse = trim - b/2): --set backlash=X=...,Y=...,"
    "Z=... (mm, the BACKLASH values of the machine's INI when it was measured) or --set "
    "backlash=0 if the joints have none, or backlash in the machine file's "
    "[compensation.linuxcnc]; nothing written")


#: Why ``--increment --set backlash=b`` (b ≠ 0) is refused (review 3, finding 3).
INCREMENT_BACKLASH_REFUSAL = (
    "--increment with --set backlash: the increments are added to the tables active during "
    "the re-check, which already carry the backlash (forward = trim + b/2, reverse = trim - "
    "b/2), so they carry none (the sum would reverse by 2b): leave out backlash, or give "
    "backlash=0; nothing written")


def _export_compensation(source: Path, fmt: str, out_dir: Path, force: bool,
                         given: dict[str, tuple[object, str]],
                         machine_path: Path | None = None,
                         allow_undetermined: bool = False, increment: bool = False,
                         temperature: str | None = None, baseline: Path | None = None) -> None:
    """Write ``fmt`` for the map of ``source``. ``given``: the options from the command line
    (value, flag); the machine file's ``[compensation]`` fills in the rest."""
    from app.compensation import compensation_input, load_map
    from reports.export.base import ExportError

    check_input(source)
    if machine_path is not None:
        check_input(machine_path)
    if baseline is not None and increment:
        raise InputError("--baseline writes the whole new tables, --increment the increments "
                         "alone: give one of them")
    config, machine_label = _machine_config(source, machine_path)
    from_file = _machine_options(source, fmt, machine_path, config, machine_label)
    chosen = {**{k: v for k, v in from_file.items() if "not used by" not in v[1]}, **given}
    scale, kins = chosen.get("scale"), chosen.get("kinematics", ("trivkins", "default"))
    if scale is not None and scale[0] == "matrix" and kins[0] not in ("volmapkins",
                                                                       "matrixkins"):
        if scale[1] == "--scale" and kins[1] in ("--kinematics", "default"):
            raise InputError("--scale matrix needs --kinematics volmapkins or matrixkins "
                             "(trivkins has no matrix)")
        raise InputError(f"scale matrix ({scale[1]}) needs kinematics volmapkins or "
                         f"matrixkins, not {kins[0]} ({kins[1]}): trivkins has no matrix")
    t = chosen.pop("tool_offset", ((0.0, 0.0, 0.0), "default"))[0]
    options = {k: v for k, (v, _src) in chosen.items()}
    report = [f"tool offset {_show_option(t)} mm ("
              + (given.get("tool_offset") or from_file.get("tool_offset")
                 or (None, "default"))[1] + ")"]
    if fmt in (*TABLE_FORMATS, "isg"):
        for key, default in (("tables", "lsq"), ("extrapolation", "hold")):
            if key not in chosen and (key != "tables" or fmt in TABLE_FORMATS):
                report.append(f"{key} {default} (default)")
    for key, (value, src) in {**from_file, **given}.items():
        if key == "tool_offset":
            continue
        over = f", overrides {from_file[key][1]}" if key in given and key in from_file else ""
        shown = _show_volume(value) if key == "volume" else _show_option(value)
        report.append(f"{key} {shown} ({src}{over})")
    if "tool_offset" in given and "tool_offset" in from_file:
        report[0] = report[0][:-1] + f", overrides {from_file['tool_offset'][1]})"
    guard_folder("-o", out_dir, (), [("", source), ("--machine", machine_path),
                                     ("--baseline", baseline)])
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a folder", str(out_dir))
    if out_dir.exists() and any(out_dir.iterdir()) and not force:
        raise InputError("folder exists and is not empty (--force writes into it)", str(out_dir))
    m, data = load_map(source)
    pitch = (data.get("kinematics") or {}).get("pitch")
    if not pitch:
        raise InputError("the error map states no compensation pitch (made by an older volmap "
                         "map?)", str(source))
    from app.export_claims import check_determined, map_u_line
    from app.machine_state import compensation_check, compensation_warning, state_of

    state = state_of(data, str(source))  # findings 3, 20: the machine the map describes
    if baseline is not None and state.compensation == "off":
        raise InputError("--baseline applies to a map measured with the controller's "
                         "compensation on (a re-check); this one records it off", str(source))
    increment_note = compensation_check(state, fmt, increment or baseline is not None,
                                        str(source))
    from app.export_thermal import export_thermal_note, shifted_map, temperature_shift

    # review 2, finding 3: the tables of the machine at 20 C or as measured (the flag, else
    # the machine file's [compensation] temperature)
    temperature_src = "--temperature"
    file_temperature = getattr(getattr(config, "compensation", None), "temperature", None)
    if file_temperature is not None:
        line = config.compensation.lines.get("temperature")
        where = f"{machine_label}{f', line {line}' if line else ''} [compensation]"
        temperature_src = (f"--temperature, overrides {where}" if temperature else where)
        temperature = temperature or file_temperature
    dk, thermal, temperature_said = temperature_shift(
        state.thermal, temperature, getattr(config, "expansion", None), str(source),
        machine_label or "the machine file")
    override = check_determined(data, fmt, options, str(source), allow_undetermined)
    if dk is not None:
        m = shifted_map(m, dk)
    report.append(f"temperature {temperature} ({temperature_src})" if temperature else
                  "temperature: the map's own basis (" + {True: "20", False: "as-measured"}.get(
                      state.thermal.corrected, "not recorded") + ", default)")
    inp = compensation_input(m, data, pitch, t)
    if "volume" in given:
        vol = given["volume"][0]
        _check_volume(vol, inp.travel, "--volume " + ",".join(
            f"{a}={lo:g}..{hi:g}" for a, (lo, hi) in vol.items()))
    if baseline is not None:  # the new tables = the active ones + the increments
        from app.export_baseline import baseline_note, load_baseline, with_baseline

        base = load_baseline(baseline, fmt, inp, options, str(source))
        inp = with_baseline(inp, base)
        increment_note = baseline_note(base)
        report.append(f"baseline {baseline} (--baseline: {base.source})")
    if fmt == "linuxcnc" and increment:  # review 3, finding 3
        # the tables active during the re-check are volmap's own and carry the backlash
        # (±b/2; LinuxCNC ignored BACKLASH then): increments added to them carry none, else
        # the sum would reverse by 2b
        b = given.get("backlash", (None, ""))[0]
        if b is not None and any(float(v) != 0.0 for v in (
                b.values() if isinstance(b, dict) else [b])):
            raise InputError(INCREMENT_BACKLASH_REFUSAL, str(source))
        options["backlash"] = 0.0
        report.append("backlash 0 (--increment: the backlash stays in the tables the "
                      "increments are added to)")
    if fmt == "linuxcnc" and "backlash" not in options:  # after the map and its checks
        raise InputError(BACKLASH_REFUSAL, str(source))
    said = {"lines": [], "warnings": []}
    if override:
        inp.notes["override"] = override
    if increment_note:
        inp.notes["compensation"] = increment_note
    inp.notes["thermal"] = export_thermal_note(thermal, fmt, temperature_said)
    try:
        if fmt in TABLE_FORMATS:  # every check before anything is written
            from reports.export.stated import stated

            said = stated(inp, fmt, options)
        elif fmt == "isg":  # beyond the measured range (review 2, #10), its sign (review 3, #12)
            from reports.export.stated import stated_isg

            said = stated_isg(inp, str(options.get("extrapolation", "hold")))
    except ExportError as exc:
        raise InputError(f"--format {fmt}: {exc}", str(source)) from None
    from app.compensation import provenance_of, write_export
    from app.machine_state import compensation_statement

    prov = provenance_of(source, report, [compensation_statement(state, increment_note)],
                         map_u_line(m, data, t))
    written = publish_folder(
        out_dir, lambda folder: write_export(fmt, inp, folder, options, prov,
                                             said if fmt in (*TABLE_FORMATS, "isg") else None),
        inputs=[("", source), ("--machine", machine_path), ("--baseline", baseline)],
        force=force,
        refuse=(ExportError, f"--format {fmt}", str(source)))
    click.echo(f"volmap export: {fmt}: " + ", ".join(str(p) for p in written))
    click.echo("volmap export: options: " + "; ".join(report))
    for line in said["lines"]:
        click.echo(f"volmap export: {line}")
    if said.get("fit") is not None:  # how a re-check is judged (review 3, finding 13)
        from reports.recheck import rule_text

        if rule_text(said["fit"]):
            click.echo(f"volmap export: {rule_text(said['fit'])}")
    for warning in said["warnings"]:
        click.echo(f"volmap export: {warning}", err=True)
    click.echo(f"volmap export: {map_u_line(m, data, t)}")
    click.echo(f"volmap export: {inp.notes['thermal']}")
    if increment_note:
        click.echo(f"volmap export: WARNING: {increment_note}", err=True)
    if compensation_warning(state):
        click.echo(f"volmap export: {compensation_warning(state)}", err=True)
    if override:
        click.echo(f"volmap export: WARNING: {override}", err=True)
