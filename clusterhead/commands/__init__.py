"""The `clusterhead` commands, one module each; `clusterhead.cli` dispatches to them. A command
parses its flags (the shared ones from `clusterhead.commands.flags` and `camnet.flags`), calls
library code with plain values, and maps the library's errors to the flag that caused them."""
