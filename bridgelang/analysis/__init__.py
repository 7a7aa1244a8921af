"""From records to verdicts: statistics, pairing, summaries, failure modes, baselines, the gate, the report."""
