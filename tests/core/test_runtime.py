"""Process tuning (fancy123/runtime.py): applied by the console scripts, never by an import."""
import os
import subprocess
import sys

import pytest

FAULTS = ("import resource, numpy as np\n"
          "np.ones(8 << 20).sum()\n"  # 64 MB, freed
          "f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
          "for _ in range(5): np.ones(8 << 20).sum()\n"
          "print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) // 5)\n")


def _python(code: str, **env_changes) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("FANCY123_MALLOC_TUNING", "OMP_WAIT_POLICY")}
    env.update(env_changes)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True).stdout.split()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc (Linux) only")
def test_tune_process_makes_large_allocations_reuse_pages_unless_opted_out():
    tune = "import fancy123.runtime as r; r.tune_process(); print(r._done)\n"
    done, faults_tuned = _python(tune + FAULTS)
    off, faults_off = _python(tune + FAULTS, FANCY123_MALLOC_TUNING="0")
    assert done == "True" and off == "False"
    # a fresh 64 MB mmap faults on every page it touches; a reused heap block does not
    assert int(faults_off) >= 8 and int(faults_tuned) * 4 < int(faults_off), (faults_tuned, faults_off)


def test_importing_the_library_changes_no_process_setting():
    code = ("import os, fancy123, fancy123.registry, fancy123.runtime as r\n"
            "print(os.environ.get('OMP_WAIT_POLICY', '-'), r._done)\n")
    assert _python(code) == ["-", "False"]


def test_tune_process_sets_the_passive_wait_policy_before_torch_loads():
    code = ("import os, fancy123.runtime as r; r.tune_process()\n"
            "print(os.environ['OMP_WAIT_POLICY'])\n")
    assert _python(code) == ["PASSIVE"]
    # a user's own choice is kept
    assert _python(code, OMP_WAIT_POLICY="ACTIVE") == ["ACTIVE"]


def test_tune_process_after_torch_warns_and_leaves_the_policy():
    code = ("import warnings, os, torch, fancy123.runtime as r\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always'); r.tune_process()\n"
            "print(os.environ.get('OMP_WAIT_POLICY', '-'), len(w))\n")
    assert _python(code) == ["-", "1"]


NUMBA_DIR = ("import os, fancy123.runtime as r; r.tune_process(); import numba\n"
             "print(numba.config.CACHE_DIR, os.path.isdir(numba.config.CACHE_DIR))\n")


def _env_without_numba_dir(**changes):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(changes)
    return env


def test_numba_cache_goes_to_a_per_user_directory(tmp_path):
    out = subprocess.run([sys.executable, "-c", NUMBA_DIR], env=_env_without_numba_dir(XDG_CACHE_HOME=str(tmp_path)),
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == [str(tmp_path / "fancy123" / "numba"), "True"]
    # a user's own NUMBA_CACHE_DIR is kept
    mine = str(tmp_path / "mine")
    out = subprocess.run([sys.executable, "-c", NUMBA_DIR], env=_env_without_numba_dir(NUMBA_CACHE_DIR=mine),
                         capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == mine


def test_unwritable_cache_directory_means_a_temporary_cache_removed_at_exit(tmp_path):
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache directory would go")
    out = subprocess.run([sys.executable, "-c", NUMBA_DIR], env=_env_without_numba_dir(XDG_CACHE_HOME=str(blocker)),
                         capture_output=True, text=True, check=True).stdout.split()
    assert out[1] == "True" and "fancy123-numba-" in out[0] and not os.path.exists(out[0])


def test_the_console_script_sets_the_cache_directory(tmp_path):
    code = ("import os, sys; sys.argv = ['fancy123', 'plugins', '--json']\n"
            "from fancy123.entrypoints import fancy123\n"
            "try:\n    fancy123()\nexcept SystemExit:\n    pass\n"
            "print(os.environ['NUMBA_CACHE_DIR'], file=sys.stderr)\n")
    out = subprocess.run([sys.executable, "-c", code], env=_env_without_numba_dir(XDG_CACHE_HOME=str(tmp_path)),
                         capture_output=True, text=True, check=True)
    assert out.stderr.strip().splitlines()[-1] == str(tmp_path / "fancy123" / "numba")
