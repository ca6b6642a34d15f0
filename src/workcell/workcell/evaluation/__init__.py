"""`workcell evaluate`: score perception output against ground truth (metrics.json, report.md, PNG figures)."""
