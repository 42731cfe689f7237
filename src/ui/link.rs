//! Frame rates and link quality: device and host frame rate over the last second,
//! RSSI with a sparkline, radio loss, CRC failures, dropped frames, missing force
//! samples and lost rows.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Stylize;
use ratatui::text::Line;
use ratatui::widgets::{Paragraph, Sparkline, Widget};

use super::App;
use super::format::{count, fixed};

/// Draws the panel.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let block = super::panel("link");
    let inner = block.inner(area);
    block.render(area, buf);
    let l = &app.snap.link;
    let w = &l.window;
    let status = l.last_status.as_ref();
    let rssi = w.rssi_dbm.or(l.last_rssi_dbm.map(f64::from));
    let lines = vec![
        Line::from(format!(
            "device {} fps  host {} fps",
            fixed(w.device_fps, 6, 2),
            fixed(w.host_fps, 6, 2)
        )),
        Line::from(format!("RSSI {} dBm ", fixed(rssi, 4, 0))),
        Line::from(format!(
            "radio loss {} % 1 s {} % all",
            fixed(w.radio_loss_pct, 5, 1),
            fixed(l.radio_loss_pct(), 5, 1)
        )),
        Line::from(format!(
            "CRC fail   link {}  radio {}",
            count(l.parse.bad_crc, 6),
            status.map_or_else(
                || format!("{:>6}", "—"),
                |s| count(u64::from(s.radio_crc_fail), 6)
            )
        )),
        Line::from(format!(
            "dropped    rx   {}  screen {}",
            status.map_or_else(
                || format!("{:>6}", "—"),
                |s| count(u64::from(s.frames_dropped), 6)
            ),
            count(app.frames_skipped, 5)
        )),
        Line::from(format!(
            "missing smp {}  lost rows {}",
            count(l.missing_samples, 6),
            count(l.lost_rows, 6)
        )),
        // the rest only where the panel has the rows (the wide layout)
        Line::from(format!(
            "frames {}  link lost {}×",
            count(l.frames, 9),
            count(u64::from(app.snap.losses), 4)
        )),
        Line::from(format!(
            "force blocks rejected {}  garbage {} B",
            count(l.force_blocks_rejected, 5),
            count(l.parse.garbage_bytes, 8)
        )),
        Line::from(format!(
            "receiver battery {} %  carrier {} kHz",
            status.map_or_else(
                || format!("{:>3}", "—"),
                |s| count(u64::from(s.battery_pct), 3)
            ),
            status.map_or_else(
                || format!("{:>7}", "—"),
                |s| count(u64::from(s.carrier_khz), 7)
            ),
        )),
        Line::from(format!(
            "mean device rate {} fps over the run",
            fixed(l.mean_device_fps(), 6, 2)
        )),
    ];
    Paragraph::new(lines).render(inner, buf);
    // the RSSI sparkline after its number, on the second line
    if inner.height > 1 && inner.width > 15 {
        let spark = Rect::new(inner.x + 14, inner.y + 1, inner.width - 14, 1);
        // −100 dBm (nothing) to −30 dBm (next to the receiver)
        let data: Vec<u64> = app
            .rssi_history
            .iter()
            .rev()
            .take(spark.width as usize)
            .rev()
            .map(|r| (i64::from(*r) + 100).clamp(0, 70) as u64)
            .collect();
        Sparkline::default()
            .data(&data)
            .max(70)
            .green()
            .render(spark, buf);
    }
}
