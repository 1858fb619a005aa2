"""Packaging: package.xml, pins, and the install layout ``ros2 run`` needs (pip route too)."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = "agv_graph_control"
EXECUTABLES = ("vehicle", "supervisor", "monitor", "scheduler", "traffic", "dispatcher")


def _shipped(exe: str) -> bool:
    return importlib.util.find_spec(f"{PKG}.nodes.{exe}") is not None


def _have_rclpy() -> bool:
    return importlib.util.find_spec("rclpy") is not None


def test_package_xml_is_format_3_with_the_runtime_dependencies():
    root = ET.parse(os.path.join(REPO, "package.xml")).getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == PKG
    deps = {e.text for e in root.findall("exec_depend")}
    for d in ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs",
              "visualization_msgs", "python3-numpy", "python3-scipy", "python3-yaml",
              "python3-matplotlib"):
        assert d in deps, d
    assert "python3-pytest" in {e.text for e in root.findall("test_depend")}
    assert root.find("export/build_type").text == "ament_python"


def test_every_requirement_is_pinned():
    lines = [ln.split("#")[0].strip() for ln in open(os.path.join(REPO, "requirements.txt"))]
    reqs = [ln for ln in lines if ln]
    assert reqs
    for r in reqs:
        assert re.fullmatch(r"[A-Za-z0-9_.\-]+==[0-9][A-Za-z0-9.]*", r), r


def test_ci_script_runs_make_test_strictly():
    path = os.path.join(REPO, ".ci", "run")
    text = open(path).read()
    assert text.startswith("#!/usr/bin/env bash\n")
    assert "set -euo pipefail" in text and "make test" in text
    assert os.access(path, os.X_OK)


def _other_python() -> str | None:
    """A Python on this machine that is not 3.11, or None."""
    import glob

    names = [shutil.which(n) for n in ("python3.12", "python3.10", "python3.13", "python3.9")]
    for path in names + sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.*/bin/python3"))):
        if path and subprocess.run([path, "-c", "import sys; sys.exit(sys.version_info[:2] == (3, 11))"],
                                   capture_output=True).returncode == 0:
            return path
    return None


def test_make_venv_refuses_a_python_that_is_not_3_11_and_says_what_to_do(tmp_path):
    other = _other_python()
    if other is None or shutil.which("make") is None:
        pytest.skip("needs make and a Python other than 3.11 on the PATH")
    venv = tmp_path / "venv"
    p = subprocess.run(["make", "-C", REPO, f"PYTHON={other}", f"VENV={venv}", "venv"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode != 0
    assert "need CPython 3.11" in p.stderr and "make PYTHON=python3.11" in p.stderr, p.stderr
    assert not venv.exists()  # refused before anything was built


def test_setup_cfg_puts_scripts_where_colcon_expects():
    text = open(os.path.join(REPO, "setup.cfg")).read()
    assert "script_dir=$base/lib/agv_graph_control" in text
    assert "install_scripts=$base/lib/agv_graph_control" in text


def _check_layout(prefix: str, env: dict) -> None:
    from ament_index_python.packages import get_package_prefix

    marker = os.path.join(prefix, "share", "ament_index", "resource_index", "packages", PKG)
    assert os.path.isfile(marker), marker
    saved = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = prefix
    try:
        assert os.path.realpath(get_package_prefix(PKG)) == os.path.realpath(prefix)
    finally:
        if saved is None:
            os.environ.pop("AMENT_PREFIX_PATH")
        else:
            os.environ["AMENT_PREFIX_PATH"] = saved
    for exe in EXECUTABLES:
        path = os.path.join(prefix, "lib", PKG, exe)
        assert os.path.isfile(path) and os.access(path, os.X_OK), path
        if not _shipped(exe):
            continue
        res = subprocess.run([path, "--help"], capture_output=True, text=True, timeout=60, env=env)
        assert res.returncode == 0, res.stderr
        assert exe in res.stdout
        res = subprocess.run([path, "--ros-args", "-p", "no_such_param_file_check:=1", "--bogus"],
                             capture_output=True, text=True, timeout=60, env=env)
        assert res.returncode == 2, (res.stdout, res.stderr)


@pytest.mark.slow
@pytest.mark.skipif(not _have_rclpy() or sys.prefix == sys.base_prefix,
                    reason="needs the project venv (make venv)")
def test_venv_has_the_ros2_run_layout():
    """`make venv` (editable install) lays out lib/<pkg>/<exe> and the ament index marker."""
    _check_layout(sys.prefix, dict(os.environ))
    share = os.path.join(sys.prefix, "share", PKG)
    for item in ("package.xml", "launch", "config"):
        assert os.path.exists(os.path.join(share, item)), item


@pytest.mark.slow
@pytest.mark.skipif(not _have_rclpy(), reason="needs rclpy (make venv)")
def test_pip_install_gives_the_ros2_run_layout(tmp_path):
    """A plain (non-editable) pip install into a fresh prefix: the data_files route."""
    src = tmp_path / "src"
    src.mkdir()
    for item in ("setup.py", "setup.cfg", "package.xml"):
        shutil.copy(os.path.join(REPO, item), src / item)
    for item in ("resource", "launch", "config", PKG):
        shutil.copytree(os.path.join(REPO, item), src / item,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    prefix = tmp_path / "prefix"
    # --ignore-installed: never uninstall the copy in the running environment.
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--ignore-installed",
                          "--no-build-isolation", "--disable-pip-version-check",
                          "--no-warn-script-location", "--prefix", str(prefix), str(src)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    share = prefix / "share" / PKG
    assert (share / "package.xml").is_file()
    assert (share / "config" / "circulating.yaml").is_file()
    assert list((share / "launch").glob("*_launch.py"))
    site = next(prefix.glob("lib/python*/site-packages"))
    # The wrappers fall back to `python3` on PATH when the prefix has no Python of its own.
    env = dict(os.environ, PYTHONPATH=str(site),
               PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    _check_layout(str(prefix), env)
    out = subprocess.run([str(prefix / "lib" / PKG / "vehicle"), "--help"], capture_output=True,
                         text=True, timeout=60, env=env)
    assert "agv_id" in out.stdout


def _imports(path: str) -> set[str]:
    """Absolute module names imported anywhere in a file (relative imports resolved)."""
    import ast

    rel = os.path.relpath(path, REPO)[:-3].split(os.sep)
    names = set()
    for node in ast.walk(ast.parse(open(path, encoding="utf-8").read(), path)):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = rel[:-node.level]
                base = ".".join(pkg + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def test_layers_only_nodes_import_rclpy_and_the_core_imports_neither_nodes_nor_cli():
    """The brief's layering: a pure core, thin ROS nodes (the only rclpy users), the CLI on top."""
    bad = []
    for folder, _, files in os.walk(os.path.join(REPO, PKG)):
        layer = os.path.relpath(folder, os.path.join(REPO, PKG)).split(os.sep)[0]
        for f in files:
            if not f.endswith(".py"):
                continue
            path = os.path.join(folder, f)
            names = _imports(path)
            ros = {n for n in names if n.split(".")[0] in ("rclpy", "rcl_interfaces", "std_msgs",
                                                             "sensor_msgs", "geometry_msgs",
                                                             "diagnostic_msgs", "visualization_msgs")}
            if ros and layer != "nodes":
                bad.append(f"{os.path.relpath(path, REPO)} imports {sorted(ros)}")
            if layer not in ("nodes", "cli", "plot", "testing"):
                up = {n for n in names if n.startswith((f"{PKG}.nodes", f"{PKG}.cli"))}
                if up:
                    bad.append(f"{os.path.relpath(path, REPO)} (core) imports {sorted(up)}")
            if layer == "nodes":
                up = {n for n in names if n.startswith(f"{PKG}.cli")}
                if up:
                    bad.append(f"{os.path.relpath(path, REPO)} imports the CLI {sorted(up)}")
            # testing/ is the top layer (docs/ARCHITECTURE.md): nothing in the package imports it.
            if layer != "testing" and any(n.startswith(f"{PKG}.testing") for n in names):
                bad.append(f"{os.path.relpath(path, REPO)} imports the testing layer")
    assert not bad, "\n".join(bad)
