"""A pyserial-like port for parser tests: every write is answered with `reply`, then nothing."""


class ScriptedPort:
    def __init__(self, reply: bytes) -> None:
        self.reply, self.buf, self.timeout, self.written = reply, b"", 0.0, b""

    def reset_input_buffer(self):
        self.buf = b""

    def write(self, data):
        self.written += data
        self.buf = self.reply

    def read(self, n):
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def close(self):
        pass
