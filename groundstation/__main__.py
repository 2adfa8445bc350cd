"""`python -m groundstation` = `gs`."""

from groundstation.cli import main

main()
