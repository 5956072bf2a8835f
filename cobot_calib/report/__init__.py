"""Reports: Markdown tables, PNG plots, Rerun recordings."""
