"""Command-line layer: parses options, calls one library function, prints. No logic of its own."""
