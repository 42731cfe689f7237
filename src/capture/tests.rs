use std::io::Write as _;

use sha2::{Digest, Sha256};

use super::*;
use crate::protocol::Info;

/// A capture of a few INFO packets, raw or compressed, with `tail` appended to the file.
fn capture(dir: &Path, compression: Compression, tail: &[u8]) -> PathBuf {
    let p = dir.join(match compression {
        Compression::Raw => "c.kcap",
        Compression::Zstd(_) => "c.kcap.zst",
    });
    let mut w = CaptureWriter::create(&p, compression, false).unwrap();
    for _ in 0..3 {
        let mut info = Vec::new();
        Info::default().encode(&mut info);
        w.received(&info).unwrap();
    }
    w.finish().unwrap();
    std::fs::OpenOptions::new()
        .append(true)
        .open(&p)
        .unwrap()
        .write_all(tail)
        .unwrap();
    p
}

#[test]
fn the_hash_is_the_whole_file_as_it_lies_on_disk() {
    let dir = tempfile::tempdir().unwrap();
    for (compression, tail) in [
        (Compression::Raw, &b""[..]),
        (Compression::Zstd(3), &b""[..]),
        // bytes past the zstd stream the decoder stops at still belong to the file
        (
            Compression::Zstd(3),
            &b"trailing bytes past the zstd frame"[..],
        ),
    ] {
        let p = capture(dir.path(), compression, tail);
        let mut packets = 0;
        let report = CaptureReader::open_hashed(&p)
            .unwrap()
            .for_each(|_| packets += 1)
            .unwrap();
        assert_eq!(packets, 3, "{p:?}");
        let file = std::fs::read(&p).unwrap();
        assert_eq!(
            report.sha256,
            Some(hex(&Sha256::digest(&file))),
            "{p:?} {tail:?}"
        );
        assert_eq!(report.file_bytes, file.len() as u64);
        let plain = CaptureReader::open(&p).unwrap().for_each(|_| {}).unwrap();
        assert_eq!(plain.sha256, None, "hashing is asked for");
    }
}

#[test]
fn the_stream_hands_out_the_packets_for_each_does() {
    let dir = tempfile::tempdir().unwrap();
    let p = capture(dir.path(), Compression::Zstd(3), b"");
    let mut all = Vec::new();
    let expect = CaptureReader::open(&p)
        .unwrap()
        .for_each(|r| all.push(r.bytes.to_vec()))
        .unwrap();
    let reader = CaptureReader::open(&p).unwrap();
    let read = reader.bytes_read();
    let mut stream = reader.stream();
    let mut got = Vec::new();
    while stream.next_read(|r| got.push(r.bytes.to_vec())).unwrap() {}
    assert!(
        !stream
            .next_read(|_| panic!("nothing after the end"))
            .unwrap()
    );
    assert_eq!(got, all);
    assert_eq!(stream.report(), expect);
    assert_eq!(
        read.load(Ordering::Relaxed),
        std::fs::metadata(&p).unwrap().len()
    );
}

#[test]
fn a_directory_is_not_a_capture() {
    let dir = tempfile::tempdir().unwrap();
    let err = CaptureReader::open(dir.path()).unwrap_err().to_string();
    assert!(err.contains("is a directory"), "{err}");
}
