"""Thin study scripts, one figure or table of a paper each (``python -m posturemap.studies.<name> --results
results``): each reads the stage artifacts of a results folder and writes a PNG with its CSV data and caption
or a markdown table.  May import every layer below it (infra to pipeline), not the CLI.
"""
