"""What people look at: the Rerun view of the room (`viz`) and the lab view of a live room
(`labview`)."""
