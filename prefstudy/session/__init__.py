"""Query sessions with people (notebook 09, served by Voilà): the session file
(:mod:`.files`), the session's logic (:mod:`.query`) and the participants' page (:mod:`.page`).
"""
