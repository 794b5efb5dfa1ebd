"""The pre-registered study (docs/preregistration.md, amended by docs/preregistration2.md):
pre-train in simulation, demonstrate and test on the lab bench, `hapticlog experiment --config NAME`.
cells (the named configurations), replicate (one replicate's data, playback, endpoints and record;
records types the record), models (encoders, step 2, generation), runner (the replicates, progress,
the analysis and report), statistics and failure_rule (registrations 1's and 2's rules), report,
figures and results (the report's tables, figures and what both read of results.json)."""
