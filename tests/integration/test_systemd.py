"""The systemd unit ``systemd/synthair-companion.service`` (issue 7, docs/deployment.md).

- ``systemd-analyze verify`` on a copy whose ExecStart exists prints nothing. It exits
  0 on unknown keys and bad values (it only warns), so any output is a failure; a
  self-check shows that an unknown key does print here.
- ``systemd-analyze security --offline=yes`` rates the exposure at most 4.5.
- The directives the deployment relies on are present with the right values.

systemd-analyze comes with Debian's ``systemd`` package (``apt-get install -y systemd``);
these tests fail rather than skip without it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "synthair-companion.service"
UNIT_NAME = UNIT.name
EXEC_START = (
    "/opt/synthair-companion/venv/bin/synthair run --config /etc/synthair-companion/service.toml"
)
MAX_EXPOSURE = 4.5

pytestmark = pytest.mark.concurrent  # times nothing (conftest.py)


def _analyze() -> str:
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.fail("systemd-analyze not found: install it with `apt-get install -y systemd`")
    return exe


def _env() -> dict[str, str]:
    # Deterministic output whatever the caller's environment: warnings and errors
    # (unknown keys, bad values, missing executables) are printed at notice and above.
    env = dict(os.environ)
    env.update(SYSTEMD_LOG_LEVEL="notice", SYSTEMD_LOG_COLOR="0", SYSTEMD_LOG_TARGET="console",
               SYSTEMD_PAGER="", SYSTEMD_COLORS="0", LC_ALL="C.UTF-8")
    return env


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([_analyze(), *args], capture_output=True, text=True, env=_env(),
                          timeout=120, check=False)


def _existing_executable() -> str:
    """An executable to stand in for the /opt venv: this venv's ``synthair``, else true."""
    candidate = Path(sys.executable).parent / "synthair"
    if candidate.is_file() and os.access(candidate, os.X_OK):
        return str(candidate)
    true = shutil.which("true")
    assert true is not None
    return true


def _copy(tmp_path: Path, extra: str = "") -> Path:
    """The unit under its own name in ``tmp_path``, with ExecStart's program replaced by
    one that exists (verify checks it); ``extra`` lines are appended to [Service]."""
    text = UNIT.read_text()
    assert text.count(EXEC_START) == 1
    text = text.replace("ExecStart=/opt/synthair-companion/venv/bin/synthair",
                        "ExecStart=" + _existing_executable())
    if extra:
        text = text.replace("\n[Install]\n", f"\n{extra}\n\n[Install]\n")
    path = tmp_path / UNIT_NAME
    path.write_text(text)
    return path


def _verify(path: Path) -> subprocess.CompletedProcess[str]:
    # only this unit's problems (not those of the host's targets), no man page lookups
    return _run("verify", "--man=no", "--recursive-errors=no", str(path))


def _directives(text: str) -> dict[str, dict[str, list[str]]]:
    """section -> key -> values in order (systemd units repeat keys)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None, f"directive outside a section: {raw!r}"
        assert "=" in line, f"not KEY=VALUE: {raw!r}"
        key, _, value = line.partition("=")
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


# --------------------------------------------------------------------------- verify
def test_verify_prints_nothing(tmp_path):
    res = _verify(_copy(tmp_path))
    output = (res.stdout + res.stderr).strip()
    assert res.returncode == 0 and output == "", (
        f"systemd-analyze verify (rc {res.returncode}) printed:\n{output}")


def test_verify_reports_an_unknown_key(tmp_path):
    # the check above means something only if verify speaks up about a bad unit here
    res = _verify(_copy(tmp_path, extra="NoSuchDirectiveForTheTest=1"))
    assert "NoSuchDirectiveForTheTest" in res.stdout + res.stderr


# ------------------------------------------------------------------------- security
def test_security_exposure_at_most_4_5(tmp_path):
    res = _run("security", "--offline=yes", "--no-pager", str(_copy(tmp_path)))
    output = res.stdout + res.stderr
    m = re.search(r"Overall exposure level for \S+:\s*(\d+(?:\.\d+)?)", output)
    assert m is not None, f"no exposure level in (rc {res.returncode}):\n{output}"
    exposure = float(m.group(1))
    assert exposure <= MAX_EXPOSURE, f"exposure {exposure} > {MAX_EXPOSURE}:\n{output}"


# --------------------------------------------------------------------------- static
def test_required_directives():
    d = _directives(UNIT.read_text())
    unit, svc, install = d["Unit"], d["Service"], d["Install"]

    def one(key: str) -> str:
        assert key in svc, f"[Service] {key}= missing"
        return svc[key][-1]

    assert one("Type") == "notify"
    assert one("NotifyAccess") == "main"
    assert one("ExecStart") == EXEC_START
    assert "-/etc/synthair-companion/environment" in svc["EnvironmentFile"]
    watchdog = one("WatchdogSec")
    assert re.fullmatch(r"\d+(s|sec)?", watchdog) and int(re.match(r"\d+", watchdog)[0]) >= 2
    assert one("Restart") == "on-failure"
    assert "RestartSec" in svc
    assert int(unit["StartLimitBurst"][-1]) >= 1 and "StartLimitIntervalSec" in unit
    assert one("DynamicUser") == "yes" or "User" in svc
    assert "dialout" in " ".join(svc["SupplementaryGroups"]).split()
    assert one("DevicePolicy") == "closed"
    allowed = {v.split()[0] for v in svc["DeviceAllow"]}
    assert {"char-ttyS", "char-ttyUSB", "char-ttyACM"} <= allowed
    assert all(v.split()[1:] == ["rw"] for v in svc["DeviceAllow"])
    assert one("ConfigurationDirectory") == "synthair-companion"
    assert one("StateDirectory") == "synthair-companion"
    for key in ("NoNewPrivileges", "ProtectHome", "PrivateTmp"):
        assert one(key) == "yes", key
    assert one("ProtectSystem") == "strict"
    families = one("RestrictAddressFamilies").split()
    assert "AF_UNIX" in families, "sd_notify needs AF_UNIX"
    assert {"AF_INET", "AF_INET6"} <= set(families)
    assert svc["CapabilityBoundingSet"] == [""], "the capability bounding set must be empty"
    assert one("UMask") == "0077"
    # settings that would break serial access (see the comments in the unit)
    assert svc.get("PrivateUsers", ["no"])[-1] in ("no", "false")
    assert svc.get("PrivateDevices", ["no"])[-1] in ("no", "false")
    assert install["WantedBy"] == ["multi-user.target"]
