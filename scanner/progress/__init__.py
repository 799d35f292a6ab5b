"""Progress events: what a long stage tells whoever watches it (the terminal's bars, the live web page).
Takes calls from the stages (:func:`~scanner.progress.events.task`, ``note``, ``artifact``); gives
events to the subscribed sinks. The lowest layer: it imports no other stage.
"""
