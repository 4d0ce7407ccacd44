"""Contact models composed of pluggable terms."""
