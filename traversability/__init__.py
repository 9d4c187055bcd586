"""Traversability: physics trials, strip datasets, CNNs and rule-based baselines (not built yet)."""

__all__: list[str] = []
