"""Parameter spaces, sampling designs, the sweep runner and the study store.

``doe`` knows nothing of physics: it evaluates any callable ``evaluate(**parameters) ->
mapping`` handed to it.
"""
