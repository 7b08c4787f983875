"""What a run leaves: telemetry, summary.json, the recording, the figures, run directories,
the progress line.
"""
