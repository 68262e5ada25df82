"""ulpes_control."""
