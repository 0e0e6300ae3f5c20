"""The acoustic network: messages, the modem an agent holds, its mailbox, and the channel
that carries messages with delay, loss and collisions."""
