"""V2V communication: messages, channel, bandwidth, range policies and latent fusion."""
