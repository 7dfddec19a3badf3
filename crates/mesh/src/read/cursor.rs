//! A bounds-checked reader over a file's bytes, for text tokens and binary
//! values alike. Nothing here can panic or allocate from a count in the file.

use crate::MeshError;

pub(crate) struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    /// 1-based line of `pos` (meaningful in text parts).
    line: usize,
    format: &'static str,
    /// Whether positions are reported as byte offsets (binary parts).
    binary: bool,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(data: &'a [u8], format: &'static str) -> Self {
        Self {
            data,
            pos: 0,
            line: 1,
            format,
            binary: false,
        }
    }

    pub(crate) fn set_binary(&mut self, b: bool) {
        self.binary = b;
    }

    pub(crate) fn pos(&self) -> usize {
        self.pos
    }

    pub(crate) fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    pub(crate) fn at_end(&self) -> bool {
        self.pos >= self.data.len()
    }

    /// An error at the current position.
    pub(crate) fn err(&self, message: impl Into<String>) -> MeshError {
        MeshError::Format {
            format: self.format,
            at: if self.binary {
                format!("byte {}", self.pos)
            } else {
                format!("line {}", self.line)
            },
            message: message.into(),
        }
    }

    /// Skips spaces, tabs, carriage returns and newlines.
    pub(crate) fn skip_ws(&mut self) {
        while let Some(&c) = self.data.get(self.pos) {
            match c {
                b'\n' => {
                    self.line += 1;
                    self.pos += 1;
                }
                b' ' | b'\t' | b'\r' | 0x0c => self.pos += 1,
                _ => break,
            }
        }
    }

    /// The next whitespace-separated token, if any.
    pub(crate) fn token(&mut self) -> Option<&'a [u8]> {
        self.skip_ws();
        let start = self.pos;
        while let Some(&c) = self.data.get(self.pos) {
            if c.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
        (self.pos > start).then(|| &self.data[start..self.pos])
    }

    /// The next token as text; `what` names it in the error.
    pub(crate) fn word(&mut self, what: &str) -> Result<&'a str, MeshError> {
        let t = self
            .token()
            .ok_or_else(|| self.err(format!("file ends where {what} was expected")))?;
        std::str::from_utf8(t).map_err(|_| self.err(format!("{what} is not text")))
    }

    /// The next token parsed as `T`.
    pub(crate) fn parse<T: std::str::FromStr>(&mut self, what: &str) -> Result<T, MeshError> {
        let w = self.word(what)?;
        w.parse::<T>()
            .map_err(|_| self.err(format!("expected {what}, found `{}`", clip(w))))
    }

    /// The next token as a float (NaN and infinities pass; meshes are
    /// validated afterwards).
    pub(crate) fn f64(&mut self, what: &str) -> Result<f64, MeshError> {
        self.parse::<f64>(what)
    }

    /// The rest of the current line (without the line break) and moves past it.
    pub(crate) fn line(&mut self) -> Option<&'a [u8]> {
        if self.at_end() {
            return None;
        }
        let start = self.pos;
        while let Some(&c) = self.data.get(self.pos) {
            if c == b'\n' {
                break;
            }
            self.pos += 1;
        }
        let mut end = self.pos;
        if self.pos < self.data.len() {
            self.pos += 1;
            self.line += 1;
        }
        if end > start && self.data[end - 1] == b'\r' {
            end -= 1;
        }
        Some(&self.data[start..end])
    }

    /// Moves past the rest of the current line.
    pub(crate) fn skip_line(&mut self) {
        let _ = self.line();
    }

    /// The next non-empty line, trimmed, as text.
    pub(crate) fn text_line(&mut self, what: &str) -> Result<&'a str, MeshError> {
        loop {
            let l = self
                .line()
                .ok_or_else(|| self.err(format!("file ends where {what} was expected")))?;
            let s = std::str::from_utf8(l).map_err(|_| {
                self.err(format!(
                    "expected {what}, found bytes that are not text (is this the right format?)"
                ))
            })?;
            let s = s.trim();
            if !s.is_empty() {
                return Ok(s);
            }
        }
    }

    /// `n` raw bytes.
    pub(crate) fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], MeshError> {
        if n > self.remaining() {
            return Err(self.err(format!(
                "file ends inside {what} ({n} bytes needed, {} left)",
                self.remaining()
            )));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// Checks that `count` items of `size` bytes fit in what is left, before
    /// anything is allocated for them.
    pub(crate) fn check_room(
        &self,
        count: u64,
        size: usize,
        what: &str,
    ) -> Result<usize, MeshError> {
        let need = (count as u128) * (size as u128);
        if need > self.remaining() as u128 {
            return Err(self.err(format!(
                "header promises {count} {what} ({need} bytes), but only {} bytes are left: truncated or corrupt file",
                self.remaining()
            )));
        }
        Ok(count as usize)
    }

    pub(crate) fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], MeshError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn i32(&mut self, le: bool, what: &str) -> Result<i32, MeshError> {
        let a = self.array::<4>(what)?;
        Ok(if le {
            i32::from_le_bytes(a)
        } else {
            i32::from_be_bytes(a)
        })
    }
    pub(crate) fn u64(&mut self, le: bool, what: &str) -> Result<u64, MeshError> {
        let a = self.array::<8>(what)?;
        Ok(if le {
            u64::from_le_bytes(a)
        } else {
            u64::from_be_bytes(a)
        })
    }
    pub(crate) fn f64_bin(&mut self, le: bool, what: &str) -> Result<f64, MeshError> {
        let a = self.array::<8>(what)?;
        Ok(if le {
            f64::from_le_bytes(a)
        } else {
            f64::from_be_bytes(a)
        })
    }
    pub(crate) fn f32_bin(&mut self, le: bool, what: &str) -> Result<f32, MeshError> {
        let a = self.array::<4>(what)?;
        Ok(if le {
            f32::from_le_bytes(a)
        } else {
            f32::from_be_bytes(a)
        })
    }

    /// Skips one line break (`\n` or `\r\n`) if one is next.
    pub(crate) fn eat_newline(&mut self) {
        if self.data.get(self.pos) == Some(&b'\r') && self.data.get(self.pos + 1) == Some(&b'\n') {
            self.pos += 2;
            self.line += 1;
        } else if self.data.get(self.pos) == Some(&b'\n') {
            self.pos += 1;
            self.line += 1;
        }
    }
}

/// A capacity that a file's count may ask for: no more than the bytes left
/// could hold at `min_bytes` each.
pub(crate) fn capped(count: u64, remaining: usize, min_bytes: usize) -> usize {
    (count.min((remaining / min_bytes.max(1)) as u64)) as usize
}

/// At most 40 characters of a token, for error messages.
pub(crate) fn clip(s: &str) -> String {
    if s.chars().count() > 40 {
        let t: String = s.chars().take(40).collect();
        format!("{t}...")
    } else {
        s.to_string()
    }
}

impl<'a> Cursor<'a> {
    /// The same data, positioned at byte `pos` (line count is not tracked
    /// across the jump).
    pub(crate) fn clone_at(&self, pos: usize) -> Cursor<'a> {
        Cursor {
            data: self.data,
            pos: pos.min(self.data.len()),
            line: self.line,
            format: self.format,
            binary: self.binary,
        }
    }
}
