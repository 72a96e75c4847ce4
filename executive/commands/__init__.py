"""Sub-commands of `pickfirst`, one module each.

A command module defines `register(subparsers)`, which adds its parser and sets
`func` (taking the parsed arguments, returning an exit status) as the parser's default.
`executive.cli.COMMANDS` lists the modules in the order `--help` shows them.
"""
