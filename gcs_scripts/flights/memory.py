"""An offline flight held in memory: no run directory, its report streams as a ``Run`` that the
report's metrics read (the baseline sweep), or only its metric samples, when nothing but the
metrics is wanted (campaign flights)."""

from __future__ import annotations

from gcs_scripts.runs.rundir import REPORT_TOPICS, Run, run_in_memory
from sitl.config import SimConfig
from sitl.offline import OfflineResult, run_offline
from sitl.scenarios import Scenario


def flight_manifest(name: str, controller: str, config: SimConfig,
                    params: dict[str, float]) -> dict:
    """What a flight's manifest says of it: the parameters and the world, as a run
    directory's does (the report recomputes eq. (60)'s angles and the applied controls with
    them)."""
    return {"scenario": name, "controller": controller, "parameters": params,
            "sim_config": config.to_dict()}


def fly_in_memory(scen: Scenario, name: str, controller: str, config: SimConfig,
                  params: dict[str, float]) -> tuple[OfflineResult, Run]:
    """Fly ``scen`` (named ``name`` in the manifest) offline; its result and its run, whose
    manifest is ``flight_manifest``'s."""
    streams: dict[str, list[bytes | memoryview]] = {t: [] for t in REPORT_TOPICS}

    def keep(topic: str, data: bytes | memoryview) -> None:
        if topic in streams:
            streams[topic].append(data)

    flown = run_offline(scen, controller, config, params, keep)
    run = run_in_memory(flight_manifest(name, controller, config, params),
                        {t: b"".join(chunks) for t, chunks in streams.items()})
    return flown, run


def fly_samples(scen: Scenario, name: str, controller: str, config: SimConfig,
                params: dict[str, float], path: str = "auto") -> tuple[OfflineResult, dict]:
    """Fly ``scen`` offline (on ``run_offline``'s ``path``) keeping no stream, only its metric
    samples (the result's ``samples``); the result and the flight's manifest, for
    ``sample_metrics`` (the same numbers as ``compute_metrics`` of ``fly_in_memory``'s run)."""
    flown = run_offline(scen, controller, config, params, samples=True, path=path)
    return flown, flight_manifest(name, controller, config, params)
