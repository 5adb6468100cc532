"""hclt inside other people's evaluation tools (each module imports its tool, which is an
optional install)."""
