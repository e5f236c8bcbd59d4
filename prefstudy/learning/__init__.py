"""Learning (notebook 05): the preference networks, their training, and notebook 05's steps."""
