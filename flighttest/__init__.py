"""The SITL flight test: fly the daemon against the simulator (`gcs fly`, sweeps, team flights,
in-process flights), the truth plots, the scenario-to-map adapter, and the checks against truth.
Depends on both sides; nothing in `gcs` imports it outside `gcs.cli`'s fly/sweep subcommands."""
