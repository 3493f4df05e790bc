"""Runnable case types, selected by ``[case] type`` in case.toml."""
