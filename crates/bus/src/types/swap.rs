//! Swapping a controller process make-before-break: the request to the launcher and
//! its progress.

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

/// Longest text carried by a [`SwapRequest`] (a gains path, or a NUL-separated argv).
pub const SWAP_TEXT_LEN: usize = 512;

/// A request to the launcher (`vsj up`) to swap a controller process make-before-break:
/// start the new one in standby, have vsj-io activate it at a cycle boundary, then stop
/// the old one. Sent by `vsj swap` and the dashboard.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vsj::SwapRequestV1")]
pub struct SwapRequest {
    /// Unique per request; the [`SwapStatus`] answers carry it.
    pub id: u64,
    /// When it was sent, ns.
    pub stamp_ns: u64,
    /// The launch file's name of the process to replace (e.g. `pid`), NUL-padded.
    pub process: [u8; 32],
    /// [`SwapRequest::SAME_PROGRAM`]: the same program, with `--gains <text>` if `text`
    /// is not empty; [`SwapRequest::COMMAND`]: `text` is the new program and its
    /// arguments, NUL-separated.
    pub mode: u32,
    /// Bytes of `text` used.
    pub text_len: u32,
    /// See `mode`.
    pub text: [u8; SWAP_TEXT_LEN],
}

impl Default for SwapRequest {
    fn default() -> Self {
        SwapRequest {
            id: 0,
            stamp_ns: 0,
            process: [0; 32],
            mode: 0,
            text_len: 0,
            text: [0; SWAP_TEXT_LEN],
        }
    }
}

impl SwapRequest {
    /// `mode`: restart the same program (optionally with new gains).
    pub const SAME_PROGRAM: u32 = 0;
    /// `mode`: a different program (a user's controller).
    pub const COMMAND: u32 = 1;

    /// A request to swap `process` for the same program with `gains` (`None`: as is).
    /// `None` if a text does not fit.
    #[must_use]
    pub fn same_program(id: u64, process: &str, gains: Option<&str>) -> Option<SwapRequest> {
        let mut r = SwapRequest {
            id,
            stamp_ns: crate::monotonic_ns(),
            mode: Self::SAME_PROGRAM,
            ..SwapRequest::default()
        };
        r.set_process(process)?;
        r.set_text(gains.unwrap_or("").as_bytes())?;
        Some(r)
    }

    /// A request to swap `process` for the program `argv[0]` with arguments `argv[1..]`.
    /// `None` if empty, if an argument contains NUL, or if it does not fit.
    #[must_use]
    pub fn command(id: u64, process: &str, argv: &[String]) -> Option<SwapRequest> {
        if argv.is_empty() || argv.iter().any(|a| a.contains('\0') || a.is_empty()) {
            return None;
        }
        let mut r = SwapRequest {
            id,
            stamp_ns: crate::monotonic_ns(),
            mode: Self::COMMAND,
            ..SwapRequest::default()
        };
        r.set_process(process)?;
        r.set_text(argv.join("\0").as_bytes())?;
        Some(r)
    }

    fn set_process(&mut self, name: &str) -> Option<()> {
        let b = name.as_bytes();
        (b.len() < self.process.len() && !b.is_empty()).then(|| self.process[..b.len()].copy_from_slice(b))
    }

    fn set_text(&mut self, b: &[u8]) -> Option<()> {
        if b.len() > SWAP_TEXT_LEN {
            return None;
        }
        self.text[..b.len()].copy_from_slice(b);
        self.text_len = u32::try_from(b.len()).ok()?;
        Some(())
    }

    /// The process name.
    #[must_use]
    pub fn process_str(&self) -> &str {
        let len = self.process.iter().position(|&b| b == 0).unwrap_or(self.process.len());
        std::str::from_utf8(&self.process[..len]).unwrap_or("")
    }

    /// The text (`None` if it is not UTF-8 or its length is out of range).
    #[must_use]
    pub fn text_str(&self) -> Option<&str> {
        let n = usize::try_from(self.text_len).ok()?;
        std::str::from_utf8(self.text.get(..n)?).ok()
    }
}

/// The launcher's progress on a [`SwapRequest`] (the last one is kept: history 1).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vsj::SwapStatusV1")]
pub struct SwapStatus {
    /// The request answered.
    pub request_id: u64,
    /// When, ns.
    pub stamp_ns: u64,
    /// The new controller's id.
    pub new_controller_id: u64,
    /// The cycle from which vsj-io obeys the new controller.
    pub switched_at_seq: u64,
    /// The new process's pid.
    pub new_pid: u32,
    /// The old process's pid.
    pub old_pid: u32,
    /// A [`SwapStage`](crate::SwapStage) code (see [`SwapStatus::stage()`]).
    pub stage: u32,
    /// Bytes of `message` used.
    pub message_len: u32,
    /// A human-readable account (the reason, on failure).
    pub message: [u8; 192],
}

impl Default for SwapStatus {
    fn default() -> Self {
        SwapStatus {
            request_id: 0,
            stamp_ns: 0,
            new_controller_id: 0,
            switched_at_seq: 0,
            new_pid: 0,
            old_pid: 0,
            stage: 0,
            message_len: 0,
            message: [0; 192],
        }
    }
}

impl SwapStatus {
    /// The stage, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `stage` holds an unknown value.
    pub fn stage(&self) -> Result<crate::SwapStage, crate::UnknownCode> {
        crate::SwapStage::try_from(self.stage)
    }

    /// Set the message (cut at a character boundary to fit).
    pub fn set_message(&mut self, text: &str) {
        let mut end = text.len().min(self.message.len());
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.message = [0; 192];
        self.message[..end].copy_from_slice(&text.as_bytes()[..end]);
        self.message_len = u32::try_from(end).unwrap_or(0);
    }

    /// The message.
    #[must_use]
    pub fn message_str(&self) -> &str {
        let n = usize::try_from(self.message_len).unwrap_or(0).min(self.message.len());
        std::str::from_utf8(&self.message[..n]).unwrap_or("")
    }
}

impl Serialize for SwapRequest {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("SwapRequest", 4)?;
        st.serialize_field("id", &self.id)?;
        st.serialize_field("process", self.process_str())?;
        st.serialize_field("mode", &self.mode)?;
        st.serialize_field("text", &self.text_str().unwrap_or("").replace('\0', " "))?;
        st.end()
    }
}

impl Serialize for SwapStatus {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("SwapStatus", 7)?;
        st.serialize_field("request_id", &self.request_id)?;
        st.serialize_field("stage", crate::SwapStage::name_of(self.stage))?;
        st.serialize_field("new_controller_id", &self.new_controller_id)?;
        st.serialize_field("switched_at_seq", &self.switched_at_seq)?;
        st.serialize_field("new_pid", &self.new_pid)?;
        st.serialize_field("old_pid", &self.old_pid)?;
        st.serialize_field("message", self.message_str())?;
        st.end()
    }
}

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<SwapRequest>() == 568);
    assert!(size_of::<SwapStatus>() == 240);
};
