"""Experiment jobs (service/experiments.py) on the Cranfield features: a job runs the same experiment as
`cadloc experiment cranfield`, its files are written whole, a stop's leftovers run again at the next
start, and the time and queue bounds hold."""

from __future__ import annotations

import time

import pytest

from cadloc.service.experiments import ExperimentLimits, ExperimentRequest, ExperimentRunner, QueueFull


def wait(runner: ExperimentRunner, jid: str, timeout: float = 180.0):
    deadline = time.time() + timeout
    while True:
        job = runner.get(jid)
        if job.status in ("done", "failed"):
            return job
        assert time.time() < deadline, f"job {jid} still {job.status}"
        time.sleep(0.2)


def test_a_job_runs_the_experiment_and_writes_its_summary_and_figures(tmp_path, cranfield_features):
    from cadloc.alignment.experiment import ExperimentConfig, run_experiment
    from cadloc.cad.cranfield import cranfield_layout

    runner = ExperimentRunner(tmp_path, lambda: cranfield_features)
    try:
        job = runner.submit(ExperimentRequest(runs=2, seed=5, method="nearest"))
        assert job.status == "queued" and job.placements == 18 and job.result is None
        done = wait(runner, job.id)
    finally:
        runner.shutdown()
    assert done.status == "done", done.detail
    instances, sequence = cranfield_layout()
    same = run_experiment(cranfield_features, instances, sequence, ExperimentConfig(runs=2, seed=5, method="nearest"))
    assert done.result["runs"] == 2 and done.result["method"] == "nearest"
    assert done.result["parts"] == same["parts"] and done.result["overall"] == same["overall"]
    names = [n for n, _, _ in instances if n != "plate_bottom"]
    assert [f.instance for f in done.figures] == names
    for f in done.figures:
        assert f.href == f"/v1/experiments/{job.id}/figures/{f.instance}.png"
        assert runner.figure(job.id, f.instance).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert runner.figure(job.id, "../job") is None
    left = [p.name for p in (tmp_path / job.id).rglob("*") if p.name.startswith(".")]
    assert not left, left  # no temporary file or work folder stays behind
    assert [j.id for j in runner.recent()] == [job.id]


def test_a_job_a_stop_left_running_runs_again_at_the_next_start(tmp_path, cranfield_features):
    first = ExperimentRunner(tmp_path, lambda: cranfield_features)
    first.shutdown()  # stopped: its worker takes nothing more
    job = first.submit(ExperimentRequest(runs=1, seed=2))
    first._update(job.id, status="running", started="2026-01-01T00:00:00Z")  # what a stop mid-run leaves
    assert first.get(job.id).status == "running"
    second = ExperimentRunner(tmp_path, lambda: cranfield_features)
    try:
        done = wait(second, job.id)
    finally:
        second.shutdown()
    assert done.status == "done" and done.result["runs"] == 1 and len(done.figures) == 9


def test_the_time_and_queue_bounds(tmp_path, cranfield_features):
    limits = ExperimentLimits(max_experiment_queue=1, experiment_timeout=0.5)
    runner = ExperimentRunner(tmp_path, lambda: cranfield_features, limits)
    try:
        job = runner.submit(ExperimentRequest(runs=3))
        with pytest.raises(QueueFull, match="retry when one has finished"):
            runner.submit(ExperimentRequest(runs=1))
        failed = wait(runner, job.id)
    finally:
        runner.shutdown()
    assert failed.status == "failed" and failed.detail == "The experiment did not finish within 0.5 s."
    assert failed.result is None and failed.figures == []
