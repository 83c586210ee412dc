"""pneubot_session."""
