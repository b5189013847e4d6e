"""What crtube's own environment and a misbehaving FMU or law can do to a run, and what they cannot:
compiled code is never stale, a zip bomb is refused in one line and hashed in constant memory, a
plant FMU's Discard is its own failure, one that returns Fatal is never called again, a law's
sys.exit is its run's failure and a Ctrl-C inside a callback interrupts the run, recording nothing."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import in_a_terminal, installed_laws
from crtube.campaigns import identity, load, run
from crtube.cli.main import cli
from crtube.controller import Scenario, paper_case, simulate
from crtube.fmu import build, fmu_path
from crtube.fmu.checksum import SUBPACKAGES, package_dirs
from crtube.fmu.fmu_file import MAX_ENTRY_BYTES, fmu_checksum

ZEROS = bytes(1 << 24)


def _fmu_with(path: Path, extra: dict[str, int | bytes]) -> Path:
    """crtube's own plant FMU with the entries ``extra`` added (an int: that many zero bytes)."""
    with zipfile.ZipFile(fmu_path()) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        for name, content in extra.items():
            if isinstance(content, bytes):
                dst.writestr(zipfile.ZipInfo(name), content)
                continue
            with dst.open(name, "w", force_zip64=True) as f:
                for _ in range(content // len(ZEROS)):
                    f.write(ZEROS)
                f.write(bytes(content % len(ZEROS)))
    return path


# ---- compiled code --------------------------------------------------------------------------------

RUN = "from crtube.controller import paper_case, simulate; print(simulate(paper_case(1), duration=0.02).to_pandas().u1.sum().hex())"


def _copy_of_crtube(root: Path) -> Path:
    """crtube's sources copied under ``root``/crtube (first on PYTHONPATH, it is the crtube imported)."""
    for name, d in zip(SUBPACKAGES, package_dirs(), strict=True):
        shutil.copytree(d, root / "crtube" / name.split(".")[1], ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(fmu_path(), root / "crtube" / "fmu")  # built from the same C sources: not built again
    return root / "crtube"


def test_a_law_edited_with_the_cache_unwritable_runs_the_new_code(tmp_path):
    """Where CRTUBE_CACHE_DIR cannot be written, the code is compiled in memory (said once), not cached
    beside the sources, where a loop compiled before the edit of a law it calls would be loaded again."""
    copy = _copy_of_crtube(tmp_path / "src")
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "numba").write_text("a file where the cache's folder would be")  # unwritable, even for root
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src"), "CRTUBE_CACHE_DIR": str(cache)}

    def run(*cache_envs: dict) -> list[tuple[str, str]]:
        """RUN in each environment, side by side (each compiles the whole loop)."""
        procs = [subprocess.Popen([sys.executable, "-c", RUN], env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True, cwd=tmp_path) for e in cache_envs]
        done = [(p, *p.communicate(timeout=900)) for p in procs]
        for p, _, err in done:
            assert p.returncode == 0, err
        return [(out.strip(), err) for _, out, err in done]

    [(before, said)] = run(env)
    law = copy / "controller" / "law.py"
    text = law.read_text()
    clip = "return min(max(u1, -u_max), u_max), min(max(u2, -u_max), u_max)"
    assert clip in text
    law.write_text(text.replace(clip, "return 0.5 * min(max(u1, -u_max), u_max), min(max(u2, -u_max), u_max)"))
    (after, _), (fresh, _) = run(env, {**env, "CRTUBE_CACHE_DIR": str(tmp_path / "fresh")})
    assert after != before
    assert after == fresh
    assert not list(copy.rglob("*.nbi")), "numba cached beside the sources"
    assert said.count("cannot be written") == 1 and "compiling in memory" in said, said


# ---- zip bombs ------------------------------------------------------------------------------------

def test_an_fmu_entry_beyond_the_size_limit_is_refused_in_one_line(tmp_path):
    bomb = _fmu_with(tmp_path / "bomb.fmu", {"resources/zeros.bin": MAX_ENTRY_BYTES + 1})
    assert bomb.stat().st_size < 10 * 2**20
    out = CliRunner().invoke(cli, ["fmu", "check", str(bomb)])
    assert out.exit_code == 2, out.output
    assert out.output == (f"crtube: error: plant.fmu: bomb.fmu: entry 'resources/zeros.bin' is {MAX_ENTRY_BYTES + 1} "
                          f"bytes unpacked, more than the {MAX_ENTRY_BYTES} crtube unpacks\n")


def test_an_fmus_checksum_streams_its_entries_in_constant_memory(tmp_path):
    """400 MB of zeros in one entry hashed with 150 MB of address space to spare."""
    size = 400 * 2**20
    fmu = _fmu_with(tmp_path / "big.fmu", {"resources/zeros.bin": size})
    h = hashlib.sha256()
    with zipfile.ZipFile(fmu) as zf:
        for name in sorted(zf.namelist()):
            h.update(name.encode() + b"\0")
            with zf.open(name) as f:
                while chunk := f.read(1 << 20):
                    h.update(chunk)
            h.update(b"\0")
    script = textwrap.dedent(f"""
        import resource, sys
        from crtube.fmu.fmu_file import fmu_checksum
        vm = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith("VmSize"))
        resource.setrlimit(resource.RLIMIT_AS, (vm + 150 * 2**20, resource.RLIM_INFINITY))
        print(fmu_checksum({str(fmu)!r}))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == h.hexdigest() == fmu_checksum(fmu)


def test_an_fmu_entry_with_an_absolute_path_is_refused_by_fmu_check_and_the_plan(tmp_path):
    fmu = _fmu_with(tmp_path / "abs.fmu", {"/tmp/crtube-outside.txt": b"x"})
    out = CliRunner().invoke(cli, ["fmu", "check", str(fmu)])
    assert out.exit_code == 2, out.output
    assert out.output == ("crtube: error: plant.fmu: abs.fmu: entry '/tmp/crtube-outside.txt' has a path outside "
                          "the FMU's folder\n")
    (tmp_path / "c.toml").write_text('[base.plant]\nfmu = "abs.fmu"\n[grid]\n"sim.h" = [1e-4, 2e-4]\n')
    plan = CliRunner().invoke(cli, ["campaign", "plan", str(tmp_path / "c.toml")])
    assert plan.exit_code == 2 and "plant.fmu: abs.fmu: entry '/tmp/crtube-outside.txt'" in plan.output, plan.output


# ---- a plant FMU that fails on purpose (tests/plants/faulty_plant.c) --------------------------------

FAULTY_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="FaultyPlant" guid="{9b0e6c1e-2f5a-4d1b-8c3e-faulty000001}"
                     variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="FaultyPlant" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="q1" valueReference="0" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="q2" valueReference="1" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="w1" valueReference="2" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="w2" valueReference="3" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="u1" valueReference="4" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="u2" valueReference="5" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="fault_at" valueReference="6" causality="parameter" variability="fixed"><Real start="1e9"/></ScalarVariable>
    <ScalarVariable name="fault" valueReference="7" causality="parameter" variability="fixed"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1"/><Unknown index="2"/><Unknown index="3"/><Unknown index="4"/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""
FAULTY_MAP = {"theta1": "q1", "theta2": "q2", "omega1": "w1", "omega2": "w2", "tau1": "u1", "tau2": "u2"}
DISCARD, ERROR, FATAL = 2, 3, 4
FATAL_MESSAGE = ("the plant FMU returned Fatal at t = 0.01 s: fmi2DoStep failed; no instance of it is used again in "
                 "this process")


# The same binary as a controller FMU: crtube's measured state into u1, u2, v1, v2 and the
# torques out of q1, q2 (a damped spring's response to them: small and finite).
FAULTY_CONTROLLER_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="FaultyController" guid="{9b0e6c1e-2f5a-4d1b-8c3e-faulty000002}"
                     variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="FaultyPlant" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="tau1" valueReference="0" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="tau2" valueReference="1" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="theta1" valueReference="4" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="theta2" valueReference="5" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="omega1" valueReference="7" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="omega2" valueReference="8" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="fault_at" valueReference="6" causality="parameter" variability="fixed"><Real start="1e9"/></ScalarVariable>
    <ScalarVariable name="fault" valueReference="7" causality="parameter" variability="fixed"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1"/><Unknown index="2"/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def faulty_binary(tmp_path_factory) -> tuple[str, bytes]:
    """tests/plants/faulty_plant.c compiled: its path inside an FMU and its bytes."""
    folder = tmp_path_factory.mktemp("faulty-binary")
    platform, suffix = build.binary_dir(2)
    lib = folder / ("FaultyPlant" + suffix)
    source = Path(__file__).resolve().parent / "plants" / "faulty_plant.c"
    build.compile_library(build.find_compiler(), [source], [], lib)
    return f"binaries/{platform}/FaultyPlant{suffix}", lib.read_bytes()


@pytest.fixture(scope="module")
def faulty(tmp_path_factory, faulty_binary) -> Path:
    """FaultyPlant.fmu, compiled from tests/plants/faulty_plant.c."""
    fmu = tmp_path_factory.mktemp("faulty") / "FaultyPlant.fmu"
    build.write_zip(fmu, {"modelDescription.xml": FAULTY_DESCRIPTION.encode(), faulty_binary[0]: faulty_binary[1]})
    return fmu


@pytest.fixture(scope="module")
def faulty_controller(tmp_path_factory, faulty_binary) -> Path:
    """FaultyController.fmu: FaultyPlant's binary as a controller FMU."""
    fmu = tmp_path_factory.mktemp("faulty-controller") / "FaultyController.fmu"
    build.write_zip(fmu, {"modelDescription.xml": FAULTY_CONTROLLER_DESCRIPTION.encode(),
                          faulty_binary[0]: faulty_binary[1]})
    return fmu


def faulty_scenario(fmu: Path, fault: int = 0, fault_at: float = 0.01, **sim) -> Scenario:
    d = paper_case(1).to_dict()
    d["plant"] = {"fmu": str(fmu), "map": FAULTY_MAP, "parameters": {"fault": fault, "fault_at": fault_at}}
    d["controller"] = {"law": "robust"}
    d["sim"] = {"interface": "CoSimulation", "h": 1e-3, "duration": 0.05, **sim}
    return Scenario.from_dict(d)


def faulty_controller_scenario(fmu: Path, fault: int = 0, fault_at: float = 0.01, **sim) -> Scenario:
    """crtube's plant under FaultyController.fmu."""
    d = paper_case(1).to_dict()
    d["controller"] = {"law": "robust", "fmu": str(fmu), "fmu_parameters": {"fault": fault, "fault_at": fault_at}}
    d["sim"] = {"interface": "CoSimulation", "h": 1e-3, "duration": 0.05, **sim}
    return Scenario.from_dict(d)


@pytest.mark.parametrize("method", ["fast", "fmpy"])
def test_a_user_plant_fmus_discard_is_a_failed_run_with_its_own_message(faulty, method):
    r = simulate(faulty_scenario(faulty, DISCARD, 0.01), method=method)
    assert r.status == "failed", r.message
    assert r.message == "the plant FMU discarded the step at t = 0.01 s; crtube's masters do not retry a step"
    assert r.metrics()["t_reached"] == pytest.approx(0.01)
    assert simulate(faulty_scenario(faulty), method=method).status in ("ok", "tube_violated")  # the same FMU, sound


@pytest.mark.parametrize("method", ["fast", "fmpy"])
def test_a_plant_fmus_error_names_the_fmi_call(faulty, method):
    r = simulate(faulty_scenario(faulty, ERROR, 0.01), method=method)
    assert (r.status, r.message) == ("failed", "the plant FMU returned an error at t = 0.01 s: fmi2DoStep failed")


FATAL_TWICE = """
import sys
from crtube.controller import simulate
from crtube.controller.fmu_session import FMUPoisoned
sys.path.insert(0, {tests!r})
from test_fmu_faults import {scenario}
from pathlib import Path
fmu = Path({fmu!r})
r = simulate({scenario}(fmu, 4, 0.01), method={method!r})
print(r.status, r.message)
try:
    simulate({scenario}(fmu), method={method!r})
except FMUPoisoned as exc:
    print(exc)
"""


def fatal_twice(fmu: Path, scenario: str, method: str) -> list[str]:
    """What a process prints that runs ``scenario`` with Fatal, then without."""
    script = FATAL_TWICE.format(tests=str(Path(__file__).resolve().parent), fmu=str(fmu), scenario=scenario,
                                method=method)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout.splitlines()


@pytest.mark.parametrize("method", ["fast", "fmpy"])
def test_an_fmu_that_returned_fatal_is_never_called_again_in_that_process(faulty, method):
    """FaultyPlant aborts the process when it is called after Fatal: freeing its instance at exit included."""
    assert fatal_twice(faulty, "faulty_scenario", method) == [
        f"failed {FATAL_MESSAGE}",
        "crtube: FaultyPlant.fmu returned Fatal earlier in this process; none of its instances is used again here"]


CONTROLLER_FATAL_MESSAGE = ("the control law reported a failure at t = 0.01 s: FaultyController.fmu: fmi2DoStep returned "
                            "Fatal; no instance of it is used again in this process")


@pytest.mark.parametrize("method", ["fast", "fmpy"])
def test_a_controller_fmu_that_returned_fatal_is_never_called_again_in_that_process(faulty_controller, method):
    """As the plant FMU: the same binary aborts the process when it is called after its Fatal."""
    assert fatal_twice(faulty_controller, "faulty_controller_scenario", method) == [
        f"failed {CONTROLLER_FATAL_MESSAGE}",
        ("crtube: FaultyController.fmu returned Fatal earlier in this process; none of its instances is used again "
         "here")]


def fatal_campaign(tmp_path: Path, fmu: Path, role: str = "plant") -> Path:
    """Three runs whose FMU (``role``: the plant's or the controller's) returns Fatal, each planned
    before a sound run of the same FMU."""
    shutil.copy(fmu, tmp_path / fmu.name)
    mapping = ", ".join(f'{k} = "{v}"' for k, v in FAULTY_MAP.items())
    if role == "plant":
        base = f"""
            [base.plant]
            fmu = "{fmu.name}"
            map = {{ {mapping} }}
            parameters = {{ fault_at = 0.01 }}
            [base.controller]
            law = "robust"
        """
    else:
        base = f"""
            [base.controller]
            law = "robust"
            fmu = "{fmu.name}"
            fmu_parameters = {{ fault_at = 0.01 }}
        """
    (tmp_path / "c.toml").write_text(textwrap.dedent(base) + textwrap.dedent(f"""
        [base.sim]
        interface = "CoSimulation"
        duration = 0.05
        [grid]
        "sim.h" = [1e-3, 5e-4, 2.5e-4]
        "{role}.{"parameters" if role == "plant" else "fmu_parameters"}.fault" = [4, 0]
    """))
    return tmp_path / "c.toml"


@pytest.mark.campaign
@pytest.mark.parametrize("executor", ["local", "dask"])
@pytest.mark.parametrize("role", ["plant", "controller"])
def test_a_worker_whose_fmu_returned_fatal_is_replaced_and_the_next_runs_are_unaffected(
        tmp_path, faulty, faulty_controller, monkeypatch, role, executor):
    """On one worker, so that every sound run comes after a Fatal one: each runs in a fresh process,
    its record the one it has alone; the Fatal FMU is never called again (FaultyPlant would abort)."""
    if executor == "dask":
        pytest.importorskip("distributed")
    after_fatal = tmp_path / "called-after-fatal.txt"
    monkeypatch.setenv("FAULTY_PLANT_AFTER_FATAL", str(after_fatal))
    campaign = load(fatal_campaign(tmp_path, faulty if role == "plant" else faulty_controller, role))
    out = run(campaign, tmp_path / "out", workers=1, executor_name=executor)
    runs = out.runs.set_index("run_id")
    fatal = runs[runs.message.str.contains("Fatal")]
    sound = runs.drop(fatal.index)
    assert len(fatal) == 3 and len(sound) == 3, runs[["status", "message"]]
    assert set(fatal.status) == {"failed"}
    assert set(fatal.message) == {FATAL_MESSAGE if role == "plant" else CONTROLLER_FATAL_MESSAGE}
    assert not after_fatal.exists(), after_fatal.read_text()  # FaultyPlant was called after its Fatal
    assert fatal.worker_pid.nunique() == 3  # each in a worker of its own: replaced after each
    by_id = {identity.run_id(r.scenario): r.scenario for r in campaign.runs}
    for run_id, row in sound.iterrows():
        alone = simulate(by_id[run_id])
        assert (row.status, row.message) == (alone.status.value, alone.message)
        m = alone.metrics()
        for key in ("t_reached", "tube_violations", "rms_e1"):
            if key in m:
                assert row[key] == m[key], key
    assert out.exit_code() in (0, 1)
    pd.testing.assert_index_equal(runs.index.sort_values(), pd.Index(sorted(by_id), name="run_id"))


# ---- unpacked FMUs ---------------------------------------------------------------------------------

UNPACK_AND_WAIT = """
import sys, time
sys.path.insert(0, {tests!r})
from pathlib import Path
from crtube.controller import paper_case, simulate
from test_fmu_faults import faulty_scenario
simulate(paper_case(1), duration=0.01)
simulate(faulty_scenario(Path({fmu!r})))
print("ran", flush=True)
time.sleep(600)
"""


def unpack_and_kill(fmu: Path, env: dict) -> None:
    """A process that runs crtube's plant and ``fmu``, killed with SIGKILL once it has."""
    script = UNPACK_AND_WAIT.format(tests=str(Path(__file__).resolve().parent), fmu=str(fmu))
    proc = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line == "ran\n", proc.communicate(timeout=60)[1][-3000:]
    finally:
        proc.kill()
        proc.wait()


def test_a_killed_process_leaves_nothing_in_tmpdir_and_the_next_reuses_the_unpacked_fmus(tmp_path, faulty):
    """FMUs are unpacked into the cache under their content's checksum, shared by every process."""
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    unpack_and_kill(faulty, {"TMPDIR": str(tmpdir)})
    assert list(tmpdir.iterdir()) == []
    from crtube.fmu import loader
    from crtube.fmu.cache_dir import cache_root
    unpacked = cache_root() / loader.UNPACKED
    mine = {loader.checksum(), fmu_checksum(faulty)}
    assert mine <= {p.name for p in unpacked.iterdir()}
    before = {p: p.stat().st_mtime_ns for c in mine for p in (unpacked / c).rglob("*")}
    unpack_and_kill(faulty, {"TMPDIR": str(tmpdir)})
    assert list(tmpdir.iterdir()) == []
    assert before == {p: p.stat().st_mtime_ns for c in mine for p in (unpacked / c).rglob("*")}  # reused as it was


def test_a_damaged_unpacked_fmu_is_unpacked_again_in_one_line(tmp_path, faulty):
    from crtube.controller import jit
    from crtube.fmu import loader
    cache = tmp_path / "cache"
    if jit.cache_dir().is_dir():  # compiled code as this build's: not compiled again
        shutil.copytree(jit.cache_dir(), cache / "numba" / jit.cache_dir().name)
    env = {**os.environ, "CRTUBE_CACHE_DIR": str(cache)}
    first = subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=900, check=True)
    folder = cache / loader.UNPACKED / loader.checksum()
    binary = next((folder / "binaries").rglob("ContinuumRobot.*"))
    binary.write_bytes(binary.read_bytes()[:1000])  # truncated: a full disk, a killed copy
    again = subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=900,
                           check=False)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout == first.stdout
    assert again.stderr.splitlines() == [(f"crtube: {folder} in the compiled-code cache is damaged (its files are "
                                          "not the FMU's); unpacking the FMU again")]
    assert binary.stat().st_size > 1000
    assert [p.name for p in (cache / loader.UNPACKED).iterdir()] == [folder.name]  # nothing left beside it


def test_with_the_cache_unwritable_an_fmu_is_unpacked_for_the_process_and_removed_at_exit(tmp_path):
    tmpdir, cache = tmp_path / "tmp", tmp_path / "cache"
    tmpdir.mkdir()
    cache.mkdir()
    (cache / "fmus-unpacked").write_text("a file where the unpacked FMUs' folder would be")
    env = {**os.environ, "TMPDIR": str(tmpdir), "CRTUBE_CACHE_DIR": str(cache)}
    script = ("from crtube.fmu import loader; from pathlib import Path; import os; d = loader.unzip_dir(); "
              f"print(d.parent == Path({str(tmpdir)!r}), (d / 'modelDescription.xml').is_file())")
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600,
                          check=False)
    assert (done.returncode, done.stdout) == (0, "True True\n"), done.stderr[-3000:]
    assert list(tmpdir.iterdir()) == []


# ---- plug-in laws that misbehave ------------------------------------------------------------------

LAWS = textwrap.dedent("""
    import os
    import sys

    class Quitting:
        version = "1"
        parameters = {}
        state_size = 0

        def __init__(self, params, model):
            pass

        def reset(self):
            pass

        def step(self, t, theta, omega, yr, dyr, ddyr, h, learn=True):
            if t >= 0.002:
                sys.exit(3)
            return 0.0, 0.0

        @property
        def state(self):
            return []

    class Slow(Quitting):
        def step(self, t, theta, omega, yr, dyr, ddyr, h, learn=True):
            if t == 0.0:
                open(os.environ["CRTUBE_TEST_LOOP_RUNNING"], "w").close()
            return 0.0, 0.0

    class BadReset(Quitting):
        def reset(self):
            raise ZeroDivisionError("no memory to start from")

    class Huge(Quitting):
        state_size = 10**12
    """)
ENTRY_POINTS = textwrap.dedent("""
    [crtube.laws]
    quitting = crtube_fault_laws:Quitting
    slow = crtube_fault_laws:Slow
    bad_reset = crtube_fault_laws:BadReset
    huge = crtube_fault_laws:Huge
    """)


@pytest.fixture
def fault_laws(tmp_path, monkeypatch):
    """The laws above, registered as an installed package's (a dist-info folder on sys.path)."""
    folder = tmp_path / "laws"
    folder.mkdir()
    with installed_laws(folder, "crtube_fault_laws", LAWS, ENTRY_POINTS, monkeypatch):
        yield folder


@pytest.mark.parametrize("method", ["fast", "fmpy"])
def test_a_laws_sys_exit_is_a_failed_run_naming_system_exit(fault_laws, method):
    r = simulate(paper_case(1).with_overrides(['controller.law="quitting"', "sim.duration=0.02"]), method=method)
    assert r.status == "failed", r.message
    assert r.message == "the control law reported a failure at t = 0.002 s: Quitting.step raised SystemExit: 3"


def test_ctrl_c_inside_a_callback_exits_130_and_writes_no_result(fault_laws, tmp_path):
    """Ctrl-C while the fmpy path's loop runs (a Python law, the plant through fmpy: every call a callback)."""
    running, out = tmp_path / "running", tmp_path / "out.parquet"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(fault_laws), os.environ.get("PYTHONPATH", "")]),
           "CRTUBE_TEST_LOOP_RUNNING": str(running)}
    crtube = str(Path(sys.executable).parent / "crtube")
    proc = subprocess.Popen(in_a_terminal([crtube, "simulate", "--case", "paper1", "--controller", "slow", "--set",
                                           'sim.method="fmpy"', "--set", "sim.duration=1000", "--out", str(out)]), env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 600
        while not running.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert stderr.splitlines()[-1] == "crtube: interrupted", stderr
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    assert not out.exists()


def test_a_laws_reset_that_raises_or_an_absurd_state_size_is_one_line(fault_laws):
    with pytest.raises(ValueError) as err:
        paper_case(1).with_overrides(['controller.law="huge"'])
    assert str(err.value) == ("controller.law: plug-in law 'huge' (crtube_fault_laws:Huge, package crtube-fault-laws "
                              "0.1): its state_size 1000000000000 is more than the 1000000 values crtube keeps for a law")
    out = CliRunner().invoke(cli, ["simulate", "--case", "paper1", "--controller", "bad_reset", "--set", "sim.duration=0.01"])
    assert out.exit_code == 1, out.output
    assert out.output.splitlines()[-1] == ("crtube: plug-in law 'bad_reset': its reset() raised ZeroDivisionError: no "
                                           "memory to start from")
    assert "Traceback" not in out.output


# ---- one line, the documented exit code ----------------------------------------------------------

def test_a_nul_byte_in_a_path_names_the_field(tmp_path):
    for d, field in (({"plant": {"fmu": "a\0b.fmu"}}, "plant.fmu"),
                     ({"reference": {"kind": "table", "path": "a\0b.csv"}}, "reference.path")):
        with pytest.raises(ValueError) as err:
            Scenario.from_dict(d, base_dir=tmp_path)
        assert str(err.value) == f"{field}: the path holds a NUL byte"


def test_a_table_reference_that_is_a_folder_says_so(tmp_path):
    (tmp_path / "table.csv").mkdir()
    with pytest.raises(ValueError) as err:
        Scenario.from_dict({"reference": {"kind": "table", "path": "table.csv"}}, base_dir=tmp_path)
    assert str(err.value) == f"reference.path: {tmp_path / 'table.csv'} is a folder; expected a table"


def test_a_deeply_nested_scenario_file_or_setting_is_bad_input_in_one_line(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("[sim]\nx = " + "[" * 100_000 + "]" * 100_000 + "\n")
    out = CliRunner().invoke(cli, ["simulate", str(deep)])
    assert (out.exit_code, out.output) == (2, f"crtube: error: scenario file: {deep}: nested 100000 levels deep; at most 32\n")
    out = CliRunner().invoke(cli, ["simulate", "--case", "paper1", "--set", "sim.x=" + "[" * 100_000 + "]" * 100_000])
    assert (out.exit_code, out.output) == (2, "crtube: error: --set sim.x: the value is nested too deeply\n")


def test_campaign_report_on_a_corrupted_manifest_names_the_file(tmp_path):
    (tmp_path / "manifest.json").write_bytes(b"\xff{not json")
    (tmp_path / "runs.parquet").write_bytes(b"")
    out = CliRunner().invoke(cli, ["campaign", "report", str(tmp_path)])
    assert out.exit_code == 2 and len(out.output.splitlines()) == 1, out.output
    assert out.output.startswith(f"crtube: error: DIR: {tmp_path / 'manifest.json'} is not a crtube manifest")


def test_a_new_out_on_a_read_only_file_system_is_bad_input(tmp_path, monkeypatch):
    import errno
    campaign = tmp_path / "c.toml"
    campaign.write_text('[base.sim]\nduration = 0.01\n[grid]\n"sim.h" = [5e-4]\n')
    mkdir = Path.mkdir

    def read_only(self, *args, **kwargs):
        if self.is_relative_to(tmp_path / "ro"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        return mkdir(self, *args, **kwargs)
    monkeypatch.setattr(Path, "mkdir", read_only)
    out = CliRunner().invoke(cli, ["campaign", "run", str(campaign), "--out", str(tmp_path / "ro" / "out")])
    assert out.exit_code == 2
    assert out.output == f"crtube: error: --out: {tmp_path / 'ro' / 'out'} cannot be created (Read-only file system)\n"
