"""Pattern fields: tuned cycles, chords, time-tuned laps, the fin controller and the supervisor's pattern field."""
