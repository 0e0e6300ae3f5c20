"""The acoustic network: the header of a message, the modem an agent holds, its mailbox,
the transducer, and the channel that carries messages with delay, loss and collisions
(the messages themselves are the protocol's: :mod:`uuvnet.robot.messages`)."""
