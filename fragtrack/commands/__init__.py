"""Sub-commands of ``fragtrack``: one module each (NAME, HELP, add_arguments, run)."""
