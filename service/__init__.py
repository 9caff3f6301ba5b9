"""nutmon.service: the monitor, the recorder, the views, the scorecard, the deployment and the command line.

Layers, each a folder; imports point down only (`tests/test_layers.py` holds it):

    cli/          the `nutmon` command, a module per verb (or group)      anything below
    nodes/        Zenoh shells: the monitor and recorder nodes             monitor, recording, estimators,
                                                                           sim, schemas
    view/         Rerun, the HTML report, the Foxglove layout              recording, monitor, sim, schemas
    evaluate/     the scorecard                                            monitor, sim, schemas
    notebook/     pandas frames of recordings and of the monitor's outputs  ingest, recording, monitor, sim,
                                                                           schemas
    ingest/       your own telemetry in: tables to samples and recordings  recording, monitor, sim, schemas
    deploy/       two-site deployment documents                            schemas
    recording/    MCAP files, and the monitor run over one                 monitor, sim, schemas
    monitor/      the pure monitor core, on message time                   estimators, sim, schemas
    estimators/   the fits: numerics over numpy arrays (numba kernels)     numpy, numba
"""

__all__ = []
