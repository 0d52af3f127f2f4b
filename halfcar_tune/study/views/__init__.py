"""What the output layer shows of a study, gathered from every room below: the report's data,
the robust view of a study with operating conditions and the sensors' view of an LQG study."""
