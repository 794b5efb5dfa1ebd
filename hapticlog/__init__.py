"""hapticlog: few-shot force-based motions from demonstration."""
