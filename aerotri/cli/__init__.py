"""Command-line interface (click).  Parsing only: arithmetic lives in the packages below."""
