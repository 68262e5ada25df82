"""ulpes_common."""
