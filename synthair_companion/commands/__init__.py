"""One module per ``synthair`` command (``add_arguments`` + ``run``)."""
