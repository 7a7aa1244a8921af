"""Bridge-CoT: (image, task, three-part text) triples distilled from a teacher planner, checked
and sampled for human review (``bridgelang dataset build`` / ``review``)."""
