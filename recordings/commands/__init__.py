"""The recordings' commands, one module each: `session` (``python -m recordings.session``), `synth`
(``python -m recordings.synth``) and `build` (``python -m recordings.build``)."""
