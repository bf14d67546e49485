"""An offline flight held in memory: no run directory, its report streams as a ``Run`` that the
report's metrics read (campaign flights, the baseline sweep)."""

from __future__ import annotations

from gcs_scripts.runs.rundir import REPORT_TOPICS, Run, run_in_memory
from sitl.config import SimConfig
from sitl.offline import OfflineResult, run_offline
from sitl.scenarios import Scenario


def fly_in_memory(scen: Scenario, name: str, controller: str, config: SimConfig,
                  params: dict[str, float]) -> tuple[OfflineResult, Run]:
    """Fly ``scen`` (named ``name`` in the manifest) offline; its result and its run, whose
    manifest holds the parameters and the world as a run directory's does (the report
    recomputes eq. (60)'s angles and the applied controls with them)."""
    streams: dict[str, list[bytes | memoryview]] = {t: [] for t in REPORT_TOPICS}

    def keep(topic: str, data: bytes | memoryview) -> None:
        if topic in streams:
            streams[topic].append(data)

    flown = run_offline(scen, controller, config, params, keep)
    run = run_in_memory({"scenario": name, "controller": controller, "parameters": params,
                         "sim_config": config.to_dict()},
                        {t: b"".join(chunks) for t, chunks in streams.items()})
    return flown, run
