"""The bad-input corpus: small files for each case, written into a folder by :func:`make`.

Each case is ``(name, files, argv, code, pattern)``: the files to write (name -> text or bytes),
the ``dsguide`` arguments (``{dir}`` is the folder), the expected exit code and a regular
expression the error message must match (it names the problem and where).
"""

from __future__ import annotations

import io
from importlib import resources
from pathlib import Path

import numpy as np

SCENE = resources.files("dsguide.data").joinpath("default_scene.toml").read_text()
SCENE_3D = (Path(__file__).resolve().parents[2] / "examples" / "scenes" / "box_task_3d.toml").read_text()


def demo_csv(rows: list[str], header: str = "t,x0,x1") -> str:
    return "\n".join([header, *rows]) + "\n"


def good_rows(n: int = 50) -> list[str]:
    t = np.linspace(0.0, 2.0, n)
    return [f"{a:.4f},{0.1 * a:.5f},{0.05 * a * a:.5f}" for a in t]


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _object_npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, times=np.array([0.0, 1.0]), positions=np.array([[0, 0], {"a": 1}], dtype=object))
    return buf.getvalue()


def scene(old: str, new: str) -> str:
    assert old in SCENE, old
    return SCENE.replace(old, new)


TRIALS_HEADER = "subject,condition,trial,success,time_s,jerk"


def trials(rows: list[str]) -> str:
    return "\n".join([TRIALS_HEADER, *rows]) + "\n"


def good_trials() -> list[str]:
    out = []
    for s in range(1, 4):
        for c in ("VS", "FL", "OL", "FR"):
            out.append(f"{s},{c},1,1,{10 + s:.1f},{1.0 + 0.1 * s:.2f}")
    return out


NAN_ROWS = good_rows()
NAN_ROWS[3] = "0.1224,nan,0.0001"
COMMENTED = ["# name: commented", "", "# a comment", *good_rows(10)]
COMMENTED[8] = "0.5,inf,0.1"  # file line 9 (the header is line 1)
LOG_META = '# meta: {"outcome": "goal", "condition": "FR", "subject": "S1"}'
LOG_HEADER = "t,xm0,xm1,vm0,vm1,xr0,xr1,vr0,vr1,uc0,uc1,uh0,uh1,active,closeness,k_perp,fault"


def log_rows(n: int = 30) -> list[str]:
    return [f"{0.01 * i:.2f},0,0,0,0,{0.001 * i:.4f},0.1,0.1,0,0,0,0,0,0,0,0,0" for i in range(n)]


def log(rows: list[str], meta: str | None = LOG_META, header: str = LOG_HEADER) -> str:
    return "\n".join(([meta] if meta else []) + [header, *rows]) + "\n"


BAD_LOG_ROWS = log_rows()
BAD_LOG_ROWS[10] = BAD_LOG_ROWS[10].replace("0.1,0.1", "0.1,abc")
NAN_LOG_ROWS = log_rows()
NAN_LOG_ROWS[5] = NAN_LOG_ROWS[5].replace(",0.1,0.1,", ",nan,0.1,", 1)

# (name, files, argv, exit code, pattern)
CLI_CASES = [
    # ---- demonstrations
    (
        "demo_nan",
        {"d.csv": demo_csv(NAN_ROWS)},
        ["learn", "{dir}/d.csv", "--out", "{dir}/o"],
        2,
        r"d\.csv, line 5: column 'x0' is NaN",
    ),
    (
        "demo_nan_after_comments",
        {"d.csv": "\n".join([COMMENTED[0], "t,x0,x1", *COMMENTED[1:]]) + "\n"},
        ["learn", "{dir}/d.csv", "--out", "{dir}/o"],
        2,
        r"d\.csv, line 10: column 'x0' is NaN or infinite",
    ),
    (
        "demo_latin1",
        {"d.csv": "t,x0,x1\n0,0,0\n# caf\xe9\n".encode("latin-1")},
        ["learn", "{dir}/d.csv", "--out", "{dir}/o"],
        2,
        r"d\.csv, line 3: .*not UTF-8",
    ),
    ("demo_text_npz", {"d.npz": "t,x0\n0,1\n"}, ["learn", "{dir}/d.npz", "--out", "{dir}/o"], 2, r"d\.npz: not an NPZ archive"),
    (
        "demo_corrupt_npz",
        {"d.npz": b"PK\x03\x04garbage"},
        ["learn", "{dir}/d.npz", "--out", "{dir}/o"],
        2,
        r"d\.npz: corrupt NPZ",
    ),
    (
        "demo_object_npz",
        {"d.npz": _object_npz()},
        ["learn", "{dir}/d.npz", "--out", "{dir}/o"],
        2,
        r"d\.npz: array 'positions' is not plain",
    ),
    (
        "demo_missing_arrays",
        {"d.npz": _npz(times=np.arange(3.0))},
        ["learn", "{dir}/d.npz", "--out", "{dir}/o"],
        2,
        r"d\.npz: missing array\(s\) \['positions'\]",
    ),
    (
        "demo_time_back",
        {"d.csv": demo_csv(["0,0,0", "0.1,0.01,0", "0.05,0.02,0"])},
        ["learn", "{dir}/d.csv", "--out", "{dir}/o"],
        2,
        r"d\.csv: .*strictly increasing",
    ),
    ("demo_one_sample", {"d.csv": demo_csv(["0,0,0"])}, ["learn", "{dir}/d.csv", "--out", "{dir}/o"], 2, r"at least 2 samples"),
    (
        "demo_bad_columns",
        {"d.csv": demo_csv(["0,0,0"], "t,x0,y1")},
        ["learn", "{dir}/d.csv", "--out", "{dir}/o"],
        2,
        r"d\.csv, line 1: unknown column\(s\) \['y1'\]",
    ),
    (
        "demo_short_row",
        {"d.csv": demo_csv(["0,0,0", "0.1,0.1,0", "0.2,0.3"])},
        ["learn", "{dir}/d.csv", "--out", "{dir}/o"],
        2,
        r"d\.csv, line 4: expected 3 values, got 2",
    ),
    (
        "demo_still",
        {"d.csv": demo_csv(["0,0,0", "0.1,0,0", "0.2,0,0"])},
        ["learn", "{dir}/d.csv", "--out", "{dir}/o"],
        2,
        r"zero-length motion",
    ),
    ("demo_missing_file", {}, ["learn", "{dir}/nope.csv", "--out", "{dir}/o"], 2, r"nope\.csv: no such demonstration file"),
    ("demo_empty_folder", {"empty/.keep": ""}, ["learn", "{dir}/empty", "--out", "{dir}/o"], 2, r"empty: no \.csv or \.npz"),
    (
        "learn_bad_attractor",
        {"d.csv": demo_csv(good_rows())},
        ["learn", "{dir}/d.csv", "--attractor", "1", "--out", "{dir}/o"],
        2,
        r"attractor has 1 values, the demonstrations have dimension 2",
    ),
    # ---- scenes
    (
        "scene_misspelt_key",
        {"s.toml": scene("time_limit = 40.0", "time_limt = 40.0")},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"s\.toml: field 'scene\.time_limt': unknown key; did you mean 'time_limit'\?",
    ),
    (
        "scene_unknown_table",
        {"s.toml": SCENE + "\n[extras]\nx = 1\n"},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"field 'extras': unknown key",
    ),
    (
        "scene_far_start",
        {"s.toml": scene("far = [0.10, 0.05]", "far = [5.0, 5.0]")},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"field 'starts\.far': \[5\.0, 5\.0\] is out of reach",
    ),
    (
        "scene_first_waypoint",
        {"s.toml": scene("[-0.047, 0.151], [-0.006", "[-0.030, 0.160], [-0.006")},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"waypoints\[0\]': the demonstration must begin at the default start",
    ),
    (
        "scene_waypoint_in_wall",
        {"s.toml": scene("[0.297, 0.389]", "[0.300, 0.200]")},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"waypoints\[6\]': the end-effector at \[0\.3, 0\.2\] touches a box",
    ),
    (
        "scene_not_toml",
        {"s.toml": "[scene\nname = 1"},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"s\.toml: not valid TOML",
    ),
    (
        "scene_bad_number",
        {"s.toml": scene("time_limit = 40.0", 'time_limit = "long"')},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"field 'scene\.time_limit': must be a finite number",
    ),
    (
        "scene_start_in_box",
        {"s.toml": scene("second = [0.02, 0.42]", "second = [0.30, 0.10]")},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"field 'starts\.second': the end-effector .* touches a box",
    ),
    ("scene_missing", {}, ["guidance", "--scene", "{dir}/none.toml", "--out", "{dir}/o"], 2, r"none\.toml: no such scene file"),
    # ---- study tables
    (
        "table_negative_time",
        {"t.csv": trials([*good_trials()[:-1], "3,FR,1,1,-4.0,1.0"])},
        ["analyze", "{dir}/t.csv", "--out", "{dir}/o"],
        2,
        r"t\.csv, line 13: column 'time_s' = -4\.0 is outside the plausible range",
    ),
    (
        "table_huge_jerk",
        {"t.csv": trials([*good_trials()[:-1], "3,FR,1,1,12.0,1e308"])},
        ["analyze", "{dir}/t.csv", "--out", "{dir}/o"],
        2,
        r"line 13: column 'jerk' = 1e308 is outside",
    ),
    (
        "table_line_numbers",
        {"t.csv": "# exported\n\n" + trials(good_trials()[:5] + ["", "# note", "3,ZZ,1,1,10,1"])},
        ["analyze", "{dir}/t.csv", "--out", "{dir}/o"],
        2,
        r"t\.csv, line 11: unknown condition 'ZZ'",
    ),
    (
        "table_duplicate",
        {"t.csv": trials([*good_trials(), "1,VS,1,1,9,1"])},
        ["analyze", "{dir}/t.csv", "--out", "{dir}/o"],
        2,
        r"line 14: duplicate trial \('1', 'VS', '1'\) \(first on line 2\)",
    ),
    (
        "table_success_value",
        {"t.csv": trials([*good_trials()[:-1], "3,FR,1,yes,10,1"])},
        ["analyze", "{dir}/t.csv", "--out", "{dir}/o"],
        2,
        r"line 13: column 'success' must be 0 or 1",
    ),
    (
        "table_missing_column",
        {"t.csv": "subject,condition,trial\n1,VS,1\n"},
        ["analyze", "{dir}/t.csv", "--out", "{dir}/o"],
        2,
        r"missing column\(s\) \['success'\]",
    ),
    (
        "preferences_unknown_subject",
        {"t.csv": trials(good_trials()), "p.csv": "subject,preferred\n1,VS\n2,FL\n3,VS\n99,OL\n"},
        ["analyze", "{dir}/t.csv", "--preferences", "{dir}/p.csv", "--out", "{dir}/o"],
        2,
        r"p\.csv: subject\(s\) '99' have no trials",
    ),
    (
        "questionnaire_range",
        {"t.csv": trials(good_trials()), "q.csv": "subject,condition,tlx\n1,VS,140\n"},
        ["analyze", "{dir}/t.csv", "--questionnaires", "{dir}/q.csv", "--out", "{dir}/o"],
        2,
        r"q\.csv, line 2: tlx must lie in \[0, 100\]",
    ),
    # ---- trial logs
    (
        "log_without_meta",
        {"logs/a.csv": log(log_rows(), meta=None)},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"a\.csv: the trial log has no outcome .*--scene",
    ),
    (
        "log_bad_number",
        {"logs/a.csv": log(BAD_LOG_ROWS)},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"a\.csv, line 13: column '[a-z]+[01]' is not a number: 'abc'",
    ),
    (
        "log_nan_position",
        {"logs/a.csv": log(NAN_LOG_ROWS)},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"a\.csv, line 8: column 'xr1' is NaN or infinite",
    ),
    (
        "log_missing_column",
        {"logs/a.csv": log(log_rows(), header=LOG_HEADER.replace(",fault", ""))},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"a\.csv, line 2: missing column\(s\) \['fault'\]",
    ),
    (
        "log_bad_meta",
        {"logs/a.csv": log(log_rows(), meta="# meta: {not json")},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"a\.csv, line 1: the '# meta:' line is not JSON",
    ),
    (
        "log_bad_outcome",
        {"logs/a.csv": log(log_rows(), meta='# meta: {"outcome": "won"}')},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"a\.csv: meta 'outcome' must be one of",
    ),
    ("metrics_no_logs", {"logs/.keep": ""}, ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"], 2, r"logs: no trial logs"),
    (
        "metrics_would_overwrite",
        {"logs/a.csv": log(log_rows()), "m.csv": "precious\n"},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"m\.csv exists; pass --force",
    ),
    (
        "metrics_no_condition",
        {"logs/a.csv": log(log_rows(), meta='# meta: {"outcome": "goal"}')},
        ["metrics", "{dir}/logs", "--out", "{dir}/m.csv"],
        2,
        r"a\.csv: no condition .*--condition",
    ),
    # ---- CLI arguments
    (
        "jobs_zero",
        {},
        ["study", "--jobs", "0", "--out", "{dir}/s"],
        2,
        r"argument --jobs: must be a positive integer \(1 or more\), got 0",
    ),
    ("jobs_negative", {}, ["study", "--jobs", "-3", "--out", "{dir}/s"], 2, r"argument --jobs: must be a positive integer"),
    (
        "subjects_zero",
        {},
        ["study", "--subjects", "0", "--out", "{dir}/s"],
        2,
        r"argument --subjects: must be a positive integer",
    ),
    (
        "trials_text",
        {},
        ["study", "--trials", "three", "--out", "{dir}/s"],
        2,
        r"argument --trials: must be a positive integer \(1 or more\), got 'three'",
    ),
    ("n_points_one", {}, ["demo", "--n-points", "1", "--out", "{dir}/o"], 2, r"argument --n-points: must be at least 2"),
    ("out_under_a_file", {"f": "x"}, ["demo", "--out", "{dir}/f/sub"], 2, r"cannot write to this output folder"),
    ("out_is_a_file", {"f": "x"}, ["study", "--subjects", "3", "--out", "{dir}/f"], 2, r"f: a file, not a folder"),
    ("lasa_unknown_method", {}, ["lasa", "--methods", "lmds,foo", "--out", "{dir}/l"], 2, r"unknown method\(s\) \['foo'\]"),
    ("lasa_unknown_shape", {}, ["lasa", "--shapes", "Nope", "--out", "{dir}/l"], 2, r"unknown shape\(s\) \['Nope'\]"),
    (
        "study_operators_file",
        {"ops.toml": "[population]\nspeeed = {mean = 1, cv = 0}\n"},
        ["study", "--operators", "{dir}/ops.toml", "--out", "{dir}/s"],
        2,
        r"ops\.toml: field 'population\.speeed': unknown parameter; did you mean 'speed'\?",
    ),
    (
        "population_unknown_name",
        {},
        ["study", "--population", "calibratd", "--out", "{dir}/s"],
        2,
        r"population 'calibratd': neither 'textbook', 'calibrated' nor an existing file",
    ),
    ("calibrate_no_logs", {"logs/.keep": ""}, ["calibrate", "{dir}/logs", "--out", "{dir}/c"], 2, r"logs: no trial logs"),
    (
        "calibrate_log_without_outcome",
        {"logs/a.csv": "t,xm0,xm1\n0,0,0\n"},
        ["calibrate", "{dir}/logs", "--out", "{dir}/c"],
        2,
        r"a\.csv, line 1: missing column",
    ),
    ("sweep_missing_file", {}, ["sweep", "{dir}/none.toml", "--out", "{dir}/w"], 2, r"none\.toml: no such sweep file"),
    (
        "sweep_unknown_parameter",
        {"s.toml": "[grid]\nk_prep = [1.0]\n"},
        ["sweep", "{dir}/s.toml", "--out", "{dir}/w"],
        2,
        r"s\.toml: field 'grid\.k_prep': unknown parameter; did you mean 'k_perp'\?",
    ),
    (
        "sweep_bad_values",
        {"s.toml": '[grid]\nk_perp = "many"\n'},
        ["sweep", "{dir}/s.toml", "--out", "{dir}/w"],
        2,
        r"grid\.k_perp': must be a non-empty list of numbers",
    ),
    (
        "teleop_unknown_device",
        {},
        ["teleop", "--device", "phantom", "--log", "{dir}/t"],
        2,
        r"unknown device 'phantom'; expected sim, forcedimension, haply\[:URL\] or replay:LOG",
    ),
    (
        "teleop_replay_missing",
        {},
        ["teleop", "--device", "replay:{dir}/none.csv", "--log", "{dir}/t"],
        2,
        r"none\.csv: no such trial log",
    ),
    ("export_missing_log", {}, ["export", "{dir}/none.csv"], 2, r"none\.csv: no such trial log"),
    (
        "scene_robot_base_2_entries",
        {"s.toml": SCENE + "\n[robot]\nbase = [0.0, 0.0]\n"},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o", "--robot", "mujoco"],
        2,
        r"field 'robot\.base': must be \(x, y, z\), 3 entries, got 2",
    ),
    (
        "scene_robot_unknown_key",
        {"s.toml": SCENE + '\n[robot]\nmodel = "ur5"\n'},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"field 'robot\.model': unknown key; expected one of \['base', 'depth', 'plane'\]",
    ),
    (
        "scene_robot_out_of_reach",
        {"s.toml": SCENE + "\n[robot]\nplane = 2.0\n"},
        ["demo", "--scene", "{dir}/s.toml", "--out", "{dir}/o", "--robot", "mujoco"],
        2,
        r"the arm cannot reach the start \[-0\.047, 0\.151\].*move \[robot\] base or plane",
    ),
    (
        "serve_3d_scene",
        {"s.toml": SCENE_3D},
        ["serve", "--scene", "{dir}/s.toml", "--out", "{dir}/o", "--port", "0"],
        2,
        r"s\.toml: the browser app draws 2-D scenes; this one is 3-D",
    ),
    (
        "serve_bad_port",
        {},
        ["serve", "--port", "70000", "--out", "{dir}/o"],
        2,
        r"port must be an integer in \[0, 65535\], got 70000",
    ),
    (
        "teleop_unknown_robot",
        {},
        ["teleop", "--robot", "ur5", "--log", "{dir}/t"],
        2,
        r"argument --robot: invalid choice: 'ur5'",
    ),
    (
        "export_bad_axes",
        {
            "l.csv": "t,xm0,xm1,vm0,vm1,xr0,xr1,vr0,vr1,uc0,uc1,uh0,uh1,active,closeness,k_perp,fault\n"
            "0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n"
        },
        ["export", "{dir}/l.csv", "--axes", "y,q"],
        2,
        r"unknown axis name\(s\) \['q'\]; axes are x, y and z",
    ),
    # ---- wave 2's surfaces (issue 25)
    ("teleop_seconds_inf", {}, ["teleop", "--seconds", "inf", "--log", "{dir}/t"], 2, r"--seconds: must be a positive, finite"),
    ("teleop_seconds_nan", {}, ["teleop", "--seconds", "nan", "--log", "{dir}/t"], 2, r"--seconds: must be a positive, finite"),
    ("teleop_seconds_negative", {}, ["teleop", "--seconds", "-1", "--log", "{dir}/t"], 2, r"--seconds: must be a positive"),
    (
        "teleop_seed_negative",
        {},
        ["teleop", "--seed", "-1", "--log", "{dir}/t"],
        2,
        r"--seed: must be an integer in \[0, 2\*\*32\)",
    ),
    ("study_seed_negative", {}, ["study", "--seed", "-1", "--out", "{dir}/s"], 2, r"--seed: must be an integer in \[0"),
    (
        "export_negative_time",
        {"l.csv": LOG_HEADER + "\n-0.5,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n0.5,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n"},
        ["export", "{dir}/l.csv", "--out", "{dir}/l.mcap"],
        2,
        r"export: the log's time at row 1 is -0\.5 s: a ROS 2 stamp holds times from 0",
    ),
    (
        "export_time_beyond_int32",
        {"l.csv": LOG_HEADER + "\n0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n3e9,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n"},
        ["export", "{dir}/l.csv", "--out", "{dir}/l.mcap"],
        2,
        r"row 2 is 3000000000\.0 s",
    ),
    (
        "export_fault_beyond_int32",
        {"l.csv": LOG_HEADER + "\n0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,5000000000\n"},
        ["export", "{dir}/l.csv", "--out", "{dir}/l.mcap"],
        2,
        r"the fault at row 1 is 5000000000, which does not fit an int32",
    ),
    (
        "export_into_a_missing_folder",
        {"l.csv": LOG_HEADER + "\n0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n"},
        ["export", "{dir}/l.csv", "--out", "{dir}/nope/l.mcap"],
        2,
        r"the folder .*nope does not exist",
    ),
    (
        "population_nan_mean",
        {"p.toml": "[population]\nspeed = {mean = nan, cv = 0.2}\n"},
        ["study", "--population", "{dir}/p.toml", "--subjects", "2", "--trials", "1", "--out", "{dir}/s"],
        2,
        r"p\.toml: field 'population\.speed\.mean': must be a finite number, got nan",
    ),
    (
        "population_inf_cv",
        {"p.toml": "[population]\nspeed = {mean = 0.1, cv = inf}\n"},
        ["study", "--population", "{dir}/p.toml", "--subjects", "2", "--trials", "1", "--out", "{dir}/s"],
        2,
        r"population\.speed\.cv': must be a finite number",
    ),
    (
        "population_boolean_mean",
        {"p.toml": "[population]\nspeed = {mean = true, cv = 0.2}\n"},
        ["study", "--population", "{dir}/p.toml", "--subjects", "2", "--trials", "1", "--out", "{dir}/s"],
        2,
        r"population\.speed\.mean': must be a finite number, got true",
    ),
    (
        "population_unknown_key",
        {"p.toml": "[population]\nspeed = {mean = 0.1, cv = 0.2, sd = 5.0}\n"},
        ["study", "--population", "{dir}/p.toml", "--subjects", "2", "--trials", "1", "--out", "{dir}/s"],
        2,
        r"population\.speed\.sd': unknown key; expected mean and cv",
    ),
    (
        "population_huge_cv",
        {"p.toml": "[population]\nspeed = {mean = 0.1, cv = 1e6}\n"},
        ["study", "--population", "{dir}/p.toml", "--subjects", "2", "--trials", "1", "--out", "{dir}/s"],
        2,
        r"population\.speed\.cv': 1e\+06 must lie in \[0, 2\]",
    ),
    (
        "population_huge_delay",
        {"p.toml": "[population]\ndelay = {mean = 1e12, cv = 0.2}\n"},
        ["study", "--population", "{dir}/p.toml", "--subjects", "2", "--trials", "1", "--out", "{dir}/s"],
        2,
        r"population\.delay\.mean': 1e\+12 is outside the plausible range \[0, 1\] \(s\)",
    ),
    (
        "sweep_negative_seed",
        {"s.toml": "[sweep]\nseed = -1\n[grid]\nk_perp = [1000]\n"},
        ["sweep", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"s\.toml: field 'sweep\.seed': must be an integer in \[0, 2\*\*32\), got -1",
    ),
    (
        "sweep_implausible_beta",
        {"s.toml": "[sweep]\n[grid]\nbeta = [0.3, 1000]\n"},
        ["sweep", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"field 'grid\.beta': 1000 is implausible: mapping scale, robot motion per master motion lies in \[0\.01, 10\]",
    ),
    (
        "sweep_thirty_million_subjects",
        {"s.toml": "[sweep]\nsubjects = 30000000\n[grid]\nk_perp = [1000]\n"},
        ["sweep", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"1 grid points x 30000000 subjects x 1 conditions = 30,000,000 tasks; one sweep runs at most 1,000,000 tasks: split it",
    ),
    (
        "sweep_population_grid_implausible",
        {"s.toml": "[sweep]\n[grid]\npopulation.delay = [0.1, 50]\n"},
        ["sweep", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"field 'grid\.population\.delay': 50 is outside the plausible range \[0, 1\]",
    ),
    (
        "robot_depth_huge",
        {"s.toml": SCENE + "\n[robot]\ndepth = 1e9\n"},
        ["guidance", "--scene", "{dir}/s.toml", "--out", "{dir}/o"],
        2,
        r"s\.toml: field 'robot\.depth': must lie in \(0, 5\] m",
    ),
]


def make(folder: Path, files: dict) -> None:
    """Write a case's files under ``folder``."""
    for name, content in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
