"""RSSI fingerprint localization: BP, ELM, PSO-GSA and EP-FPG networks (not built yet)."""

__all__: list[str] = []
