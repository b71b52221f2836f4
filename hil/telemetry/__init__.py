"""Rerun telemetry off the 1 kHz path: layout and blueprint, stream, flusher process, server, read-back."""
