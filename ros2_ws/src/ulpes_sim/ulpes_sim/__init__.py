"""ulpes_sim."""
