"""
Hyperparameter search shared by workers through a real PostgreSQL server (issue #17).

A throwaway server is started with the Debian PostgreSQL binaries (``initdb`` / ``pg_ctl``, as the ``postgres``
user when the tests run as root, since the server refuses root) in a temporary folder, on a free local port. The
tests are skipped, with a reason, where no binaries exist; ``.ci/run`` installs them so that CI runs the tests.
"""

import glob
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator

import optuna
import pytest

from sb3_moorl.zoo.distributed import create_storage, create_study_safely, is_rdb_url

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATASET = "test/pendulum/random-v0"
# A tiny trial: 100 steps, learning from step 90, one evaluation of one episode
TRIAL = ["-n", "100", "-params", "learning_starts:90", "--eval-episodes", "1", "--n-evaluations", "1"]
TRIAL += ["--sampler", "random", "--pruner", "none", "--no-optim-plots", "--verbose", "0"]


def _postgres_bin() -> str | None:
    # Debian links pg_ctl into /usr/local/bin or not at all; the server's own folder holds createdb too
    on_path = shutil.which("pg_ctl")
    for folder in [
        os.path.dirname(os.path.realpath(on_path)) if on_path else "",
        *sorted(glob.glob("/usr/lib/postgresql/*/bin")),
    ]:
        if folder and all(os.path.exists(os.path.join(folder, name)) for name in ("initdb", "pg_ctl", "createdb")):
            return folder
    return None


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def postgres_url() -> Iterator[str]:
    """A fresh PostgreSQL server and database; the URL of the database. The server and its folder go at the end."""
    bin_dir = _postgres_bin()
    if bin_dir is None:
        pytest.skip("no PostgreSQL server binaries (initdb, pg_ctl): install Debian's postgresql package")
    as_postgres = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    folder = tempfile.mkdtemp(prefix="moorl-postgres-")
    data = os.path.join(folder, "data")
    if as_postgres:
        shutil.chown(folder, user="postgres")
    port = _free_port()

    def run(*command: str) -> None:
        done = subprocess.run([*as_postgres, *command], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, f"{' '.join(command)} failed:\n{done.stdout}\n{done.stderr}"

    started = False
    try:
        run(os.path.join(bin_dir, "initdb"), "-D", data, "-U", "postgres", "--auth=trust", "--no-sync")
        options = f"-p {port} -k {folder} -c listen_addresses=127.0.0.1 -c fsync=off"
        log = os.path.join(folder, "server.log")
        run(os.path.join(bin_dir, "pg_ctl"), "-D", data, "-o", options, "-l", log, "-w", "start")
        started = True
        run(os.path.join(bin_dir, "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", "optuna")
        yield f"postgresql://postgres@127.0.0.1:{port}/optuna"
    finally:
        if started:
            subprocess.run([*as_postgres, os.path.join(bin_dir, "pg_ctl"), "-D", data, "-m", "immediate", "stop"], timeout=60)
        shutil.rmtree(folder, ignore_errors=True)


def _worker(url: str, study: str, log_folder: str, seed: int, *budget: str) -> subprocess.Popen:
    """A ``python -m sb3_moorl.train -optimize`` worker process, as a job scheduler would start it."""
    command = [sys.executable, "-m", "sb3_moorl.train", "--dataset", DATASET, "-optimize", *TRIAL, *budget]
    command += ["--storage", url, "--study-name", study, "--seed", str(seed), "-f", log_folder]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _finish(worker: subprocess.Popen, timeout: float = 600) -> str:
    output, _ = worker.communicate(timeout=timeout)
    assert worker.returncode == 0, output[-3000:]
    return output


def test_is_rdb_url():
    assert is_rdb_url("postgresql://user@host/db") and is_rdb_url("sqlite:///study.db")
    assert not is_rdb_url("logs/study.log") and not is_rdb_url(None)


@pytest.mark.slow
def test_two_workers_started_together(pendulum_dataset, postgres_url, tmp_path):
    start = time.perf_counter()
    workers = [_worker(postgres_url, "together", str(tmp_path), seed, "--n-trials", "2") for seed in (1, 2)]
    outputs = [_finish(worker) for worker in workers]
    elapsed = time.perf_counter() - start

    study = optuna.load_study(storage=postgres_url, study_name="together")
    trials = study.trials
    print(f"two workers, 2 trials each: {len(trials)} trials in {elapsed:.1f} s")  # the note reports this
    assert [trial.state for trial in trials] == [optuna.trial.TrialState.COMPLETE] * 4
    # none lost or duplicated: 4 distinct trial numbers, 2 from each worker process
    assert sorted(trial.number for trial in trials) == [0, 1, 2, 3]
    per_worker = Counter(trial.user_attrs["worker"] for trial in trials)
    assert sorted(per_worker.values()) == [2, 2], per_worker
    assert {worker.pid for worker in workers} == {int(name.split(":")[-1]) for name in per_worker}
    assert all("Number of finished trials" in output for output in outputs)

    # A third process reads the best trial's hyperparameters back
    read = subprocess.run(
        [
            sys.executable,
            "-c",
            "import optuna, sys, json; s = optuna.load_study(storage=sys.argv[1], study_name='together'); "
            "print(json.dumps({'number': s.best_trial.number, 'params': s.best_params}))",
            postgres_url,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert read.returncode == 0, read.stderr
    best = json.loads(read.stdout.strip().splitlines()[-1])
    assert best == {"number": study.best_trial.number, "params": study.best_params}
    assert {"inner_steps", "learning_rate", "offline_ratio"} <= set(best["params"])


@pytest.mark.slow
def test_killed_worker_trial_is_failed_and_run_again(pendulum_dataset, postgres_url, tmp_path):
    """One worker is killed mid-trial; the other finishes the study's budget (RL Zoo's --max-total-trials)."""
    budget = ["--max-total-trials", "3", "--heartbeat-interval", "1"]
    # The trial to kill must still be running when the signal arrives, on any machine: its budget (10M steps, days
    # of training) is out of reach, so the test does not hang on a race between the kill and the trial's end (#36)
    victim = _worker(postgres_url, "killed", str(tmp_path), 1, *budget, "-n", "10000000")  # the last -n counts
    try:
        storage = create_storage(postgres_url, heartbeat_interval=1)
        running = _wait_for_running_trial(storage, "killed", victim)
        killed_trial = running.number
    finally:  # killed whatever happens: a failed wait would leave its 10M-step trial running after the test
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=60)

    survivor = _worker(postgres_url, "killed", str(tmp_path), 2, *budget)
    _finish(survivor)
    trials = {trial.number: trial for trial in optuna.load_study(storage=postgres_url, study_name="killed").trials}
    states = Counter(trial.state for trial in trials.values())
    # the killed trial is marked failed (not left running), and the budget is met by the other worker
    assert trials[killed_trial].state == optuna.trial.TrialState.FAIL
    assert states[optuna.trial.TrialState.COMPLETE] == 3 and states[optuna.trial.TrialState.RUNNING] == 0
    # ... which ran the failed trial again, with its hyperparameters (RetryFailedTrialCallback)
    retried = [trial for trial in trials.values() if trial.system_attrs.get("failed_trial") == killed_trial]
    assert len(retried) == 1 and retried[0].params == trials[killed_trial].params


def _wait_for_running_trial(
    storage: optuna.storages.BaseStorage, study_name: str, worker: subprocess.Popen, timeout: float = 300
) -> optuna.trial.FrozenTrial:
    """
    The first trial of ``worker`` that is running and has sampled all its hyperparameters. Optuna stores each
    parameter as it is suggested, so a trial with some ``params`` may still be sampling (a worker killed then leaves
    a partial set, and its retry samples the rest); the sampler sets the ``batch_size`` attribute after its last one.
    """
    deadline = time.time() + timeout
    while time.time() < deadline:
        assert worker.poll() is None, "the worker ended before it was killed"
        if any(summary.study_name == study_name for summary in optuna.get_all_study_summaries(storage=storage)):
            study = optuna.load_study(storage=storage, study_name=study_name)
            for trial in study.get_trials(states=(optuna.trial.TrialState.RUNNING,)):
                if trial.user_attrs.get("worker", "").endswith(f":{worker.pid}") and "batch_size" in trial.user_attrs:
                    return trial
        time.sleep(0.5)
    pytest.fail(f"the worker started no trial in {timeout} s")


def test_create_study_twice_is_one_study(postgres_url):
    storage = create_storage(postgres_url)
    first = create_study_safely(storage, "twice")
    second = create_study_safely(create_storage(postgres_url), "twice")
    assert first._study_id == second._study_id
    assert len(optuna.get_all_study_summaries(storage=storage)) == 1
