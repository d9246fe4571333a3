//! save / load: exact round trips on both layouts, and rejection of damaged or foreign files.

mod common;
use common::*;
use ea_buffer::{Buffer, BufferError, Dims, EaConfig, Layout, MatchMode, Norm, RewardFn};

fn filled(layout: Layout) -> Buffer {
    let d = Dims {
        num_agents: 3,
        obs_dim: 2,
        ref_dim: 1,
        achieved_dim: 1,
        dyn_dim: 6,
        act_dim: 1,
    };
    let cfg = EaConfig {
        tolerance: 0.2,
        norm: Norm::Linf,
        match_mode: MatchMode::PerAgent,
        max_segment_len: Some(3),
        batch_assembled_fraction: Some(0.25),
        ..Default::default()
    };
    let b = Buffer::with_layout(120, d, cfg, 11, layout).unwrap();
    let rf = RewardFn::default();
    for ep in 0..8u64 {
        let mut x = Batch::new(ep % 2 == 0);
        for s in 0..12u64 {
            let lv = |f: u64| {
                (0..3)
                    .map(|k| ((ep + s + f + k) % 4) as f64 * 0.1)
                    .collect::<Vec<_>>()
            };
            let rv = RefVals {
                achieved: lv(0),
                reference: lv(1),
                next_achieved: lv(2),
                next_reference: lv(3),
            };
            x.push(&d, ep, s, &rv, s == 11, false, &rf);
        }
        b.add(&x.t()).unwrap();
        b.assemble();
    }
    b.end_episode(&[42]);
    b
}

#[test]
fn round_trip_is_exact() {
    for layout in [Layout::Columns, Layout::Rows] {
        let b = filled(layout);
        assert!(b.len_assembled() > 0);
        let bytes = b.encode();
        let c = Buffer::decode(&bytes, "mem").unwrap();
        assert_eq!(c.layout(), layout);
        assert_eq!(c.dims(), b.dims());
        assert_eq!(c.config(), b.config());
        assert_eq!(c.capacity_real(), b.capacity_real());
        assert_eq!(c.snapshot(), b.snapshot());
        assert_eq!(c.stats().asm, b.stats().asm);
        assert_eq!(c.episodes(), b.episodes());
        c.check_index().unwrap();
        assert_eq!(c.encode(), bytes, "encode(decode(x)) == x");
        // a file written in one layout can be re-encoded identically, except for the layout code
        let p = std::env::temp_dir().join(format!(
            "ea_buffer_rt_{}_{:?}.eab",
            std::process::id(),
            layout
        ));
        b.save(&p).unwrap();
        let d = Buffer::load(&p).unwrap();
        assert_eq!(d.snapshot(), b.snapshot());
        std::fs::remove_file(&p).unwrap();
    }
}

#[test]
fn damaged_files_are_rejected() {
    let bytes = filled(Layout::Columns).encode();
    let corrupt = |b: &[u8]| match Buffer::decode(b, "x") {
        Err(BufferError::Corrupt { message, .. }) => message,
        Ok(_) => panic!("accepted a damaged file"),
        Err(e) => panic!("wrong error {e:?}"),
    };
    assert!(corrupt(&bytes[..bytes.len() - 1]).contains("truncated"));
    assert!(corrupt(&bytes[..bytes.len() / 3]).contains("truncated"));
    assert!(corrupt(&bytes[..10]).contains("truncated"));
    assert!(corrupt(b"").contains("not a masac"));
    assert!(
        corrupt(b"\x89PNG\r\n\x1a\n0000000000000000000000000000000000").contains("not a masac")
    );
    // every single-bit flip in the payload is caught (sampled over the file)
    for pos in (8..bytes.len() - 24).step_by(bytes.len() / 97 + 1) {
        let mut b = bytes.clone();
        b[pos] ^= 0x10;
        let m = corrupt(&b);
        assert!(
            m.contains("checksum") || m.contains("version") || m.contains("layout"),
            "{pos}: {m}"
        );
    }
    // a future version is refused by name
    let mut b = bytes.clone();
    b[8] = 9;
    assert!(corrupt(&b).contains("version 9"));
    // a missing file is an I/O error, not corruption
    assert!(matches!(
        Buffer::load("/nonexistent/dir/x.eab"),
        Err(BufferError::Io { .. })
    ));
}

/// The buffer that `tests/data/format_v1.eab` holds: written by the version-1 code (before
/// `achieved_dim` existed) from exactly these calls.
fn v1_fixture_contents() -> Buffer {
    let d = Dims::new(2, 2, 2, 1, 1);
    let cfg = EaConfig {
        tolerance: 0.15,
        norm: Norm::L1,
        match_mode: MatchMode::Joint,
        ..Default::default()
    };
    let b = Buffer::with_layout(60, d, cfg, 5, Layout::Rows).unwrap();
    let rf = RewardFn::default();
    for ep in 0..6u64 {
        let mut x = Batch::new(true);
        for s in 0..8u64 {
            let lv = |f: u64| {
                (0..4)
                    .map(|k| ((ep + s + f + k) % 3) as f64 * 0.1)
                    .collect::<Vec<_>>()
            };
            let rv = RefVals {
                achieved: lv(0),
                reference: lv(1),
                next_achieved: lv(2),
                next_reference: lv(1),
            };
            x.push(&d, ep, s, &rv, false, s == 7, &rf);
        }
        b.add(&x.t()).unwrap();
        b.assemble();
    }
    b
}

#[test]
fn version_1_files_are_read_with_achieved_dim_equal_to_ref_dim() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/format_v1.eab");
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 1);
    let old = Buffer::load(path).unwrap();
    let want = v1_fixture_contents();
    assert_eq!(old.dims(), want.dims());
    assert_eq!(old.dims().achieved_dim, 2);
    assert_eq!(old.config(), want.config());
    assert_eq!(old.layout(), Layout::Rows);
    assert!(old.len_assembled() > 0);
    assert_eq!(old.snapshot(), want.snapshot());
    assert_eq!(old.episodes(), want.episodes());
    let (s, w) = (old.stats().asm, want.stats().asm);
    assert_eq!(
        (
            s.passes,
            s.matches_found,
            s.rows_assembled_total,
            s.episodes_assembled
        ),
        (
            w.passes,
            w.matches_found,
            w.rows_assembled_total,
            w.episodes_assembled
        )
    );
    old.check_index().unwrap();
    // saving writes the current version, which reads back identically
    let again = old.encode();
    assert_eq!(
        u32::from_le_bytes(again[8..12].try_into().unwrap()),
        ea_buffer::FORMAT_VERSION
    );
    assert_eq!(ea_buffer::FORMAT_VERSION, 2);
    let c = Buffer::decode(&again, "mem").unwrap();
    assert_eq!(c.snapshot(), want.snapshot());
    assert_eq!(c.encode(), again);
}

#[test]
fn round_trip_with_achieved_dim_below_ref_dim() {
    let d = Dims::new(2, 2, 3, 1, 1).with_achieved_dim(1);
    for (layout, mode) in [
        (Layout::Columns, MatchMode::Joint),
        (Layout::Rows, MatchMode::PerAgent),
    ] {
        let cfg = EaConfig {
            tolerance: 0.15,
            match_mode: mode,
            ..Default::default()
        };
        let b = Buffer::with_layout(80, d, cfg, 3, layout).unwrap();
        let rf = RewardFn::default();
        for ep in 0..6u64 {
            let mut x = Batch::new(false);
            for s in 0..8u64 {
                // per agent k: achieved ((ep + s + f + k) mod 3) / 10, reference (that value,
                // then a preview 10 + s, 20 + ep that is never matched)
                let ach = |f: u64| {
                    (0..2)
                        .map(|k| ((ep + s + f + k) % 3) as f64 * 0.1)
                        .collect::<Vec<_>>()
                };
                let refv = |f: u64| {
                    ach(f)
                        .into_iter()
                        .flat_map(|t| [t, 10.0 + s as f64, 20.0 + ep as f64])
                        .collect::<Vec<_>>()
                };
                let rv = RefVals {
                    achieved: ach(0),
                    reference: refv(1),
                    next_achieved: ach(2),
                    next_reference: refv(1),
                };
                x.push(&d, ep, s, &rv, false, s == 7, &rf);
            }
            b.add(&x.t()).unwrap();
            b.assemble();
        }
        assert!(b.len_assembled() > 0, "{mode:?}");
        let bytes = b.encode();
        let c = Buffer::decode(&bytes, "mem").unwrap();
        assert_eq!(c.dims(), d);
        assert_eq!(c.dims().achieved_dim, 1);
        assert_eq!(c.snapshot(), b.snapshot());
        assert_eq!(c.encode(), bytes);
        c.check_index().unwrap();
        // a further pass after loading behaves like one on the original
        for buf in [&b, &c] {
            buf.end_episode(&[0, 1, 2, 3, 4, 5]);
            buf.assemble();
        }
        assert_eq!(c.snapshot(), b.snapshot());
    }
}
