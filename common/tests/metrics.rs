//! `MetricsLog` round trips: what a run writes, read back by our own readers.

use hive_common::metrics::tensorboard::{FILE_VERSION, read_events};
use hive_common::metrics::{CSV_FILE, MetricsError, MetricsLog, names, read_csv};
use std::path::PathBuf;

/// A fresh directory under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("hive-metrics-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn tensorboard_scalars_read_back_equal_with_every_crc_checked() {
    let dir = TempDir::new("tb");
    let mut log = MetricsLog::create(&dir.0).unwrap();
    type Row = (u64, f64, Vec<(&'static str, f64)>);
    let rows: Vec<Row> = (0..50u64)
        .map(|i| {
            let x = i as f64;
            let scalars = vec![
                (names::EPISODIC_RETURN, 10.0 + 3.5 * x),
                (names::VALUE_LOSS, 1.0 / (1.0 + x)),
                (names::APPROX_KL, -0.001 * x), // negative values must survive too
            ];
            (i * 2048, 0.25 * x, scalars)
        })
        .collect();
    for (step, wall, scalars) in &rows {
        log.log(*step, *wall, scalars).unwrap();
    }
    // No explicit flush: `log` must have pushed everything to the file already (a live TensorBoard).
    let events = read_events(log.events_path()).unwrap();

    assert_eq!(
        events.len(),
        rows.len() + 1,
        "one file-version event, then one event per log call"
    );
    assert_eq!(events[0].file_version.as_deref(), Some(FILE_VERSION));
    let start = events[0].wall_time;
    assert!(start > 1.7e9, "wall time is Unix seconds, got {start}");
    for (event, (step, wall, scalars)) in events[1..].iter().zip(&rows) {
        assert_eq!(event.step, *step as i64);
        assert!((event.wall_time - (start + wall)).abs() < 1e-6);
        let expected: Vec<(String, f32)> = scalars.iter().map(|(n, v)| (n.to_string(), *v as f32)).collect();
        assert_eq!(event.scalars, expected);
    }
    let name = log
        .events_path()
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .to_string();
    assert!(name.starts_with("events.out.tfevents."), "{name}");
}

#[test]
fn a_corrupted_byte_in_an_event_file_is_detected() {
    let dir = TempDir::new("tb-corrupt");
    let mut log = MetricsLog::create(&dir.0).unwrap();
    log.log(100, 1.0, &[(names::EPISODIC_RETURN, 42.0)]).unwrap();
    let path = log.events_path().to_path_buf();
    let good = std::fs::read(&path).unwrap();
    assert_eq!(read_events(&path).unwrap().len(), 2);

    // Flip one bit in every position in turn: each must fail a CRC (or a length check), never decode.
    for i in 0..good.len() {
        let mut bad = good.clone();
        bad[i] ^= 0x10;
        std::fs::write(&path, &bad).unwrap();
        match read_events(&path) {
            Err(MetricsError::CorruptEvents { .. }) => {}
            other => panic!("byte {i} flipped was not detected: {other:?}"),
        }
    }
    // A file cut short (a writer killed mid-record) is refused too.
    std::fs::write(&path, &good[..good.len() - 3]).unwrap();
    let err = read_events(&path).unwrap_err().to_string();
    assert!(err.contains("past the end"), "{err}");
}

#[test]
fn csv_round_trip_with_missing_and_unknown_names() {
    let dir = TempDir::new("csv");
    let mut log = MetricsLog::create(&dir.0).unwrap();
    log.log(0, 0.0, &[("a", 1.0), ("b", 2.5)]).unwrap();
    log.log(10, 0.5, &[("b", -3.0)]).unwrap(); // "a" missing
    log.log(20, 1.0, &[("a", f64::NAN), ("new", 7.0), ("b", 1e-9)])
        .unwrap(); // NaN, unknown name
    log.log(30, 1.5, &[("b", 0.1 + 0.2), ("a", 123456789.123)])
        .unwrap(); // other order
    log.flush().unwrap();
    assert_eq!(log.csv_columns(), ["a", "b"]);

    let text = std::fs::read_to_string(dir.0.join(CSV_FILE)).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "env_steps,wall_s,a,b");
    assert_eq!(lines[2], "10,0.5,,-3");
    assert_eq!(lines[3], "20,1,,0.000000001");

    let table = read_csv(&dir.0.join(CSV_FILE)).unwrap();
    assert_eq!(table.columns, ["env_steps", "wall_s", "a", "b"]);
    assert_eq!(table.rows.len(), 4);
    assert_eq!(table.column("env_steps").unwrap(), [0.0, 10.0, 20.0, 30.0]);
    let a = table.column("a").unwrap();
    assert_eq!(a[0], 1.0);
    assert!(a[1].is_nan() && a[2].is_nan());
    assert_eq!(a[3], 123456789.123, "values read back exactly");
    assert_eq!(table.column("b").unwrap(), [2.5, -3.0, 1e-9, 0.1 + 0.2]);
    assert!(table.column("new").is_none());
    assert_eq!(table.metric_names().collect::<Vec<_>>(), ["a", "b"]);

    // The name only TensorBoard got is there; the NaN is not.
    let events = read_events(log.events_path()).unwrap();
    let tags: Vec<&str> = events[3].scalars.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(tags, ["new", "b"]);
    assert_eq!(events[3].scalars[0].1, 7.0);
}

#[test]
fn bad_first_row_names_and_existing_runs_are_refused() {
    let dir = TempDir::new("names");
    let mut log = MetricsLog::create(&dir.0).unwrap();
    let err = log.log(0, 0.0, &[("a,b", 1.0)]).unwrap_err();
    assert!(matches!(err, MetricsError::BadName { .. }), "{err}");
    assert!(err.to_string().contains("comma"), "{err}");
    assert!(
        log.log(0, 0.0, &[("x", 1.0), ("x", 2.0)]).is_err(),
        "duplicate name"
    );
    assert!(log.log(0, 0.0, &[("wall_s", 1.0)]).is_err(), "reserved name");

    // A second log in the same directory would overwrite the first run's metrics.csv.
    let err = MetricsLog::create(&dir.0)
        .err()
        .expect("second create must fail")
        .to_string();
    assert!(err.contains("metrics.csv"), "{err}");
}

#[test]
fn malformed_csv_names_the_line() {
    let dir = TempDir::new("malformed");
    let path = dir.0.join("metrics.csv");
    std::fs::write(&path, "env_steps,wall_s,a\n0,0,1\n\n10,0.5\n").unwrap();
    let err = read_csv(&path).unwrap_err();
    assert!(matches!(err, MetricsError::MalformedCsv { line: 4, .. }), "{err}");
    assert!(
        err.to_string().contains("2 cells, but the header has 3 columns"),
        "{err}"
    );

    std::fs::write(&path, "env_steps,wall_s,a\n0,0,abc\n").unwrap();
    let err = read_csv(&path).unwrap_err().to_string();
    assert!(
        err.contains(":2:") && err.contains("\"abc\"") && err.contains("column a"),
        "{err}"
    );

    // A row being written right now (no line break yet) is left out, not an error; a complete one is read.
    std::fs::write(&path, "env_steps,wall_s,a\n0,0,1\n10,0.5,2\n20,1").unwrap();
    assert_eq!(read_csv(&path).unwrap().rows.len(), 2);
    std::fs::write(&path, "env_steps,wall_s,a\n0,0,1\n10,0.5,2").unwrap();
    assert_eq!(read_csv(&path).unwrap().rows.len(), 2);

    std::fs::write(&path, "").unwrap();
    assert!(read_csv(&path).unwrap_err().to_string().contains("empty"));
    let missing = dir.0.join("nope.csv");
    let err = read_csv(&missing).unwrap_err().to_string();
    assert!(err.contains("nope.csv"), "{err}");
}

#[test]
fn reads_an_event_file_written_by_tensorboard() {
    // Written by TensorBoard's own EventFileWriter (tests/fixtures/tensorboard/make_fixture.py): a
    // file_version event with source metadata, a log message, then ten summaries.
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/tensorboard/events.out.tfevents.fixture");
    let events = read_events(&path).unwrap();
    assert_eq!(events.len(), 12);
    assert_eq!(events[0].file_version.as_deref(), Some(FILE_VERSION));
    assert!(events[1].scalars.is_empty(), "a log message carries no scalars");
    for (i, event) in events[2..].iter().enumerate() {
        let x = i as f64;
        assert_eq!(event.step, 1000 * i as i64);
        assert_eq!(event.wall_time, 1.7e9 + x);
        let expected = vec![
            ("charts/episodic_return".to_string(), (10.0 * x + 0.5) as f32),
            ("losses/value_loss".to_string(), (1.0 / (x + 1.0)) as f32),
        ];
        assert_eq!(event.scalars, expected);
    }
}

#[test]
fn append_continues_a_resumed_runs_csv_and_drops_a_cut_off_line() {
    let dir = TempDir::new("append");
    {
        let mut log = MetricsLog::create(&dir.0).unwrap();
        log.log(10, 1.5, &[("a", 1.0), ("b", 2.0)]).unwrap();
        log.log(20, 3.25, &[("a", 3.0), ("b", 4.0)]).unwrap();
    }
    // A process killed mid-row leaves half a line.
    let path = dir.0.join(CSV_FILE);
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("30,4.");
    std::fs::write(&path, &text).unwrap();

    let (mut log, last_wall) = MetricsLog::append(&dir.0, 20).unwrap();
    assert_eq!(last_wall, 3.25, "wall time goes on from the last complete row");
    assert_eq!(log.csv_columns(), ["a", "b"], "columns come from the old header");
    log.log(30, 5.0, &[("b", 6.0), ("a", 5.0)]).unwrap();
    drop(log);

    let table = read_csv(&path).unwrap();
    assert_eq!(table.columns, ["env_steps", "wall_s", "a", "b"]);
    assert_eq!(table.column("env_steps").unwrap(), [10.0, 20.0, 30.0]);
    assert_eq!(table.column("a").unwrap(), [1.0, 3.0, 5.0]);
    assert_eq!(table.column("b").unwrap(), [2.0, 4.0, 6.0]);
    let events: Vec<_> = std::fs::read_dir(&dir.0)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("events.out.tfevents"))
        .collect();
    assert_eq!(events.len(), 2, "the resumed run writes its own event file");
}

#[test]
fn append_cuts_both_records_back_to_the_checkpoints_step() {
    let dir = TempDir::new("append-cut");
    let old_events;
    {
        let mut log = MetricsLog::create(&dir.0).unwrap();
        for step in [10, 20, 30, 40] {
            log.log(step, step as f64 / 10.0, &[("a", step as f64)]).unwrap();
        }
        old_events = log.events_path().to_path_buf();
    }
    // A learner killed mid-record leaves half an event behind the ones past its checkpoint.
    let mut bytes = std::fs::read(&old_events).unwrap();
    bytes.extend_from_slice(&[7; 9]);
    std::fs::write(&old_events, &bytes).unwrap();

    // Resumed from a checkpoint at step 20: rows and events of steps 30 and 40 go.
    let (mut log, last_wall) = MetricsLog::append(&dir.0, 20).unwrap();
    assert_eq!(last_wall, 2.0, "wall time goes on from the last row kept");
    log.log(30, 2.5, &[("a", 31.0)]).unwrap();
    drop(log);
    let table = read_csv(&dir.0.join(CSV_FILE)).unwrap();
    assert_eq!(table.column("env_steps").unwrap(), [10.0, 20.0, 30.0]);
    assert_eq!(table.column("a").unwrap(), [10.0, 20.0, 31.0]);
    let steps: Vec<i64> = read_events(&old_events)
        .unwrap()
        .iter()
        .filter(|e| !e.scalars.is_empty())
        .map(|e| e.step)
        .collect();
    assert_eq!(
        steps,
        [10, 20],
        "the old event file ends at the checkpoint, whole records only"
    );
}
