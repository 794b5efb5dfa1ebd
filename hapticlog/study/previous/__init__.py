"""The earlier one-simulator study (`hapticlog experiment --config previous`, docs/results_previous.md):
records (its typed records), pipeline (the stages end to end), playback (the simulation pool),
analysis (RMSEs, significance, the latent space) and report (tables and figures)."""
