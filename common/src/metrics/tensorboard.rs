//! TensorBoard event files: a writer for scalars and a reader that checks every CRC.
//!
//! An event file is a TFRecord file: each record is
//! `u64 length (LE) | masked CRC-32C of those 8 bytes | data | masked CRC-32C of data`, and each record's
//! data is one protobuf `tensorflow.Event`. We hand-encode the few fields scalars need instead of pulling in
//! a protobuf stack (the `tensorboard-rs` crate brings protobuf 2, image and more for the same bytes):
//!
//! ```text
//! Event   { double wall_time = 1; int64 step = 2; string file_version = 3; Summary summary = 5; }
//! Summary { repeated Value value = 1; }
//! Value   { string tag = 1; float simple_value = 2; }
//! ```
//!
//! The first record carries `file_version = "brain.Event:2"`, as TensorFlow writes it; TensorBoard reads
//! every file in a directory whose name contains `tfevents`.

use super::MetricsError;
use super::crc32c::masked_crc32c;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Written as the first event of every file; TensorBoard uses it to recognise the format version.
pub const FILE_VERSION: &str = "brain.Event:2";

/// Appends scalar events to one `events.out.tfevents.<unix_secs>.<hostname>` file.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
    // Reused encoding buffers: one event per training update, no allocation once they have grown.
    summary: Vec<u8>,
    event: Vec<u8>,
}

impl EventWriter {
    /// Creates a new event file in `dir` (which must exist) and writes the file-version event.
    /// `wall_time` is seconds since the Unix epoch, used for the file name and the first event.
    pub fn create(dir: &Path, wall_time: f64) -> Result<EventWriter, MetricsError> {
        let base = format!("events.out.tfevents.{}.{}", wall_time as u64, hostname());
        // Two writers started in the same second in the same directory must not share a file.
        let mut suffix = 0u32;
        let (path, file) = loop {
            let name = if suffix == 0 {
                base.clone()
            } else {
                format!("{base}.{suffix}")
            };
            let path = dir.join(name);
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => break (path, file),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && suffix < 1000 => suffix += 1,
                Err(source) => {
                    return Err(MetricsError::Io {
                        path,
                        action: "create",
                        source,
                    });
                }
            }
        };
        let mut writer = EventWriter {
            path,
            out: BufWriter::new(file),
            summary: Vec::new(),
            event: Vec::new(),
        };
        writer.event.clear();
        encode_event_header(&mut writer.event, wall_time, 0);
        put_len_delimited(&mut writer.event, 3, FILE_VERSION.as_bytes());
        writer.write_record()?;
        writer.flush()?;
        Ok(writer)
    }

    /// The file this writer appends to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one event holding every scalar in `scalars` at `step`, as `f32` (the `simple_value` field's
    /// type). NaN means "no value this update" (no episode finished, say) and is left out, as the CSV
    /// leaves its cell empty; infinities are kept, a diverging loss should show.
    pub fn write_scalars(
        &mut self,
        step: i64,
        wall_time: f64,
        scalars: &[(&str, f64)],
    ) -> Result<(), MetricsError> {
        self.summary.clear();
        for &(tag, value) in scalars.iter().filter(|(_, v)| !v.is_nan()) {
            // Value { tag = 1; simple_value = 2 }: its length is known before encoding it.
            let value_len = 1 + varint_len(tag.len() as u64) + tag.len() + 1 + 4;
            put_key(&mut self.summary, 1, WIRE_LEN);
            put_varint(&mut self.summary, value_len as u64);
            put_len_delimited(&mut self.summary, 1, tag.as_bytes());
            put_key(&mut self.summary, 2, WIRE_FIXED32);
            self.summary.extend_from_slice(&(value as f32).to_le_bytes());
        }
        self.event.clear();
        encode_event_header(&mut self.event, wall_time, step);
        put_key(&mut self.event, 5, WIRE_LEN);
        put_varint(&mut self.event, self.summary.len() as u64);
        self.event.extend_from_slice(&self.summary);
        self.write_record()
    }

    /// Pushes buffered records to the file, so a running TensorBoard sees them.
    pub fn flush(&mut self) -> Result<(), MetricsError> {
        self.out.flush().map_err(|source| MetricsError::Io {
            path: self.path.clone(),
            action: "write",
            source,
        })
    }

    fn write_record(&mut self) -> Result<(), MetricsError> {
        let len = (self.event.len() as u64).to_le_bytes();
        let result = (|| {
            self.out.write_all(&len)?;
            self.out.write_all(&masked_crc32c(&len).to_le_bytes())?;
            self.out.write_all(&self.event)?;
            self.out.write_all(&masked_crc32c(&self.event).to_le_bytes())
        })();
        result.map_err(|source| MetricsError::Io {
            path: self.path.clone(),
            action: "write",
            source,
        })
    }
}

/// One decoded event.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub wall_time: f64,
    pub step: i64,
    pub file_version: Option<String>,
    /// The summary's values that carry a `simple_value`, as (tag, value).
    pub scalars: Vec<(String, f32)>,
}

/// Reads every event of a file, checking both CRCs of each record. A record cut short at the end (a writer
/// still running) is an error too: the caller asked for the whole file.
pub fn read_events(path: &Path) -> Result<Vec<Event>, MetricsError> {
    let bytes = read(path)?;
    let corrupt = |offset: usize, reason: String| MetricsError::CorruptEvents {
        path: path.to_path_buf(),
        offset: offset as u64,
        reason,
    };
    let mut events = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let (data, next) = record_at(&bytes, at).map_err(|(offset, reason)| corrupt(offset, reason))?;
        events.push(decode_event(data).map_err(|reason| corrupt(at + 12, reason))?);
        at = next;
    }
    Ok(events)
}

/// Cuts an event file (of a run being resumed) after its last event at or before `step`, and after its
/// last whole record: a learner killed after its checkpoint wrote events the resumed run writes again,
/// and may have left half a record. Events are in step order, so the first later one ends the file.
pub fn truncate_after(path: &Path, step: i64) -> Result<(), MetricsError> {
    let bytes = read(path)?;
    let mut keep = 0usize;
    while keep < bytes.len() {
        let Ok((data, next)) = record_at(&bytes, keep) else {
            break;
        };
        if decode_event(data).map_or(true, |e| e.step > step) {
            break;
        }
        keep = next;
    }
    if keep == bytes.len() {
        return Ok(());
    }
    OpenOptions::new()
        .write(true)
        .open(path)
        .and_then(|f| f.set_len(keep as u64))
        .map_err(|source| MetricsError::Io {
            path: path.to_path_buf(),
            action: "truncate",
            source,
        })
}

fn read(path: &Path) -> Result<Vec<u8>, MetricsError> {
    std::fs::read(path).map_err(|source| MetricsError::Io {
        path: path.to_path_buf(),
        action: "read",
        source,
    })
}

/// The data of the record at byte `at` with both CRCs checked, and where the next record starts; or
/// the offset and what is wrong.
fn record_at(bytes: &[u8], at: usize) -> Result<(&[u8], usize), (usize, String)> {
    let header = bytes
        .get(at..at.saturating_add(12))
        .ok_or_else(|| (at, "record header cut short (expected 12 bytes)".to_string()))?;
    let (len_bytes, len_crc) = header.split_at(8);
    if masked_crc32c(len_bytes) != u32_le(len_crc) {
        return Err((at, "length CRC does not match".into()));
    }
    let len = u64::from_le_bytes(len_bytes.try_into().unwrap_or_default());
    let data_start = at + 12;
    let remaining = (bytes.len() - data_start) as u64;
    if len.saturating_add(4) > remaining {
        return Err((at, format!("record of {len} bytes runs past the end of the file")));
    }
    let data_end = data_start + len as usize;
    let data = &bytes[data_start..data_end];
    if masked_crc32c(data) != u32_le(&bytes[data_end..data_end + 4]) {
        return Err((data_start, "data CRC does not match".into()));
    }
    Ok((data, data_end + 4))
}

// ---- protobuf encoding: just the wire types the Event needs ----

const WIRE_VARINT: u8 = 0;
const WIRE_FIXED64: u8 = 1;
const WIRE_LEN: u8 = 2;
const WIRE_FIXED32: u8 = 5;

fn put_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn varint_len(value: u64) -> usize {
    (64 - (value | 1).leading_zeros() as usize).div_ceil(7)
}

fn put_key(out: &mut Vec<u8>, field: u32, wire: u8) {
    put_varint(out, ((field as u64) << 3) | wire as u64);
}

fn put_len_delimited(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    put_key(out, field, WIRE_LEN);
    put_varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn encode_event_header(out: &mut Vec<u8>, wall_time: f64, step: i64) {
    put_key(out, 1, WIRE_FIXED64);
    out.extend_from_slice(&wall_time.to_le_bytes());
    // proto3 leaves a zero out, so protobuf's own encoder would too: keep our bytes canonical.
    if step != 0 {
        put_key(out, 2, WIRE_VARINT);
        put_varint(out, step as u64); // int64: negative values as their 10-byte two's complement
    }
}

// ---- protobuf decoding: any field, so files from TensorFlow or PyTorch read too ----

/// A cursor over one protobuf message.
struct Fields<'a> {
    bytes: &'a [u8],
    at: usize,
}

enum FieldValue<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Bytes(&'a [u8]),
    Fixed32([u8; 4]),
}

impl<'a> Fields<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Fields { bytes, at: 0 }
    }

    fn varint(&mut self) -> Result<u64, String> {
        let mut value = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *self.bytes.get(self.at).ok_or("varint cut short")?;
            self.at += 1;
            value |= ((byte & 0x7f) as u64) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err("varint longer than 10 bytes".into())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&end| end <= self.bytes.len());
        let end = end.ok_or_else(|| format!("field of {n} bytes runs past its message"))?;
        let slice = &self.bytes[self.at..end];
        self.at = end;
        Ok(slice)
    }

    /// The next (field number, value), or `None` at the end of the message.
    fn next_field(&mut self) -> Result<Option<(u64, FieldValue<'a>)>, String> {
        if self.at == self.bytes.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let value = match (key & 7) as u8 {
            WIRE_VARINT => FieldValue::Varint(self.varint()?),
            WIRE_FIXED64 => FieldValue::Fixed64(self.take(8)?.try_into().expect("8 bytes")),
            WIRE_LEN => {
                let len = self.varint()?;
                FieldValue::Bytes(self.take(usize::try_from(len).map_err(|_| "huge length")?)?)
            }
            WIRE_FIXED32 => FieldValue::Fixed32(self.take(4)?.try_into().expect("4 bytes")),
            other => return Err(format!("unsupported protobuf wire type {other}")),
        };
        Ok(Some((key >> 3, value)))
    }
}

fn decode_event(data: &[u8]) -> Result<Event, String> {
    let mut event = Event {
        wall_time: 0.0,
        step: 0,
        file_version: None,
        scalars: Vec::new(),
    };
    let mut fields = Fields::new(data);
    while let Some((field, value)) = fields.next_field()? {
        match (field, value) {
            (1, FieldValue::Fixed64(b)) => event.wall_time = f64::from_le_bytes(b),
            (2, FieldValue::Varint(v)) => event.step = v as i64,
            (3, FieldValue::Bytes(b)) => event.file_version = Some(String::from_utf8_lossy(b).into_owned()),
            (5, FieldValue::Bytes(summary)) => decode_summary(summary, &mut event.scalars)?,
            _ => {} // graph, log message, session log...: not scalars
        }
    }
    Ok(event)
}

fn decode_summary(data: &[u8], scalars: &mut Vec<(String, f32)>) -> Result<(), String> {
    let mut fields = Fields::new(data);
    while let Some((field, value)) = fields.next_field()? {
        let (1, FieldValue::Bytes(value)) = (field, value) else {
            continue;
        };
        let (mut tag, mut simple) = (None, None);
        let mut value_fields = Fields::new(value);
        while let Some((field, value)) = value_fields.next_field()? {
            match (field, value) {
                (1, FieldValue::Bytes(b)) => tag = Some(String::from_utf8_lossy(b).into_owned()),
                (2, FieldValue::Fixed32(b)) => simple = Some(f32::from_le_bytes(b)),
                _ => {} // images, histograms, tensors
            }
        }
        if let (Some(tag), Some(value)) = (tag, simple) {
            scalars.push((tag, value));
        }
    }
    Ok(())
}

fn u32_le(bytes: &[u8]) -> u32 {
    u32::from_le_bytes(bytes.try_into().expect("4 bytes"))
}

/// This machine's name for the file name, as TensorFlow puts it there; "localhost" if unknown.
fn hostname() -> String {
    let from_file = |p: &str| std::fs::read_to_string(p).ok().map(|s| s.trim().to_string());
    let name = from_file("/proc/sys/kernel/hostname")
        .or_else(|| from_file("/etc/hostname"))
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_default();
    // Keep the file name a plain name whatever the host is called.
    let name: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() { "localhost".into() } else { name }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_round_trip_with_the_length_we_predict() {
        for value in [0u64, 1, 127, 128, 300, 16_383, 16_384, u32::MAX as u64, u64::MAX] {
            let mut buf = Vec::new();
            put_varint(&mut buf, value);
            assert_eq!(buf.len(), varint_len(value), "{value}");
            assert_eq!(Fields::new(&buf).varint().unwrap(), value);
        }
    }

    #[test]
    fn a_known_event_encodes_to_the_bytes_protobuf_gives() {
        // Event{wall_time: 1.5, step: 3, summary: {value: [{tag: "a", simple_value: 2.0}]}}, the bytes
        // worked out by hand from the protobuf encoding rules.
        let mut summary = vec![0x0a, 0x08, 0x0a, 0x01, b'a', 0x15];
        summary.extend_from_slice(&2.0f32.to_le_bytes());
        let mut expected = vec![0x09];
        expected.extend_from_slice(&1.5f64.to_le_bytes());
        expected.extend_from_slice(&[0x10, 0x03, 0x2a, summary.len() as u8]);
        expected.extend_from_slice(&summary);

        let dir = std::env::temp_dir().join(format!("hive-tb-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut writer = EventWriter::create(&dir, 1.0).unwrap();
        writer.write_scalars(3, 1.5, &[("a", 2.0)]).unwrap();
        assert_eq!(writer.event, expected);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
