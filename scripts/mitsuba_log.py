"""Mitsuba 3's phase times from its log, in seconds, for scripts/peer-rounds and
scripts/scale-bench."""
import re

# The units of Mitsuba's util::time_string.
UNIT_SECONDS = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}
TIME = r"([0-9.]+)(us|ms|s|m|h)\)"
PATTERNS = {
    # Each mesh's read, in the debug log (-v) only.
    "load": r"B in " + TIME,
    "build": r"Embree ready\. \(took " + TIME,
    "render": r"Rendering finished\. \(took " + TIME,
}


def phases(text):
    """Each phase's seconds, summed over its lines; a phase the log has no line for is left out."""
    found = {phase: re.findall(pattern, text) for phase, pattern in PATTERNS.items()}
    return {phase: sum(float(v) * UNIT_SECONDS[u] for v, u in hits) for phase, hits in found.items() if hits}
