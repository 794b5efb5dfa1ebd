"""The studies `hapticlog experiment` runs, one sub-package each: `registered` (the pre-registered
lab study, docs/preregistration2.md: cells, replicates, the registrations' statistics and report)
and `previous` (the earlier one-simulator study, `--config previous`: the pipeline over its stages,
the playback pool, the latent-space analysis and the report). `config` is what both share."""
