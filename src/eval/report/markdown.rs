//! `report.md`: the tables as GitHub-flavoured Markdown with the figures linked beside them.

use std::fmt::Write;

use super::tables::Table;
use super::Figures;
use crate::eval::record::EvalRecord;

fn table(t: &Table) -> String {
    let cell = |s: &String| s.replace('|', "\\|");
    let mut out = format!("### {}\n\n| {} |\n|", t.title, t.header.iter().map(cell).collect::<Vec<_>>().join(" | "));
    out.push_str(&" --- |".repeat(t.header.len()));
    out.push('\n');
    for row in &t.rows {
        let _ = writeln!(out, "| {} |", row.iter().map(cell).collect::<Vec<_>>().join(" | "));
    }
    let _ = writeln!(out, "\n{}\n", t.note);
    out
}

/// The Markdown report.
pub fn markdown(record: &EvalRecord, tables: &[Table], figures: &Figures) -> String {
    let mut md = format!(
        "# Evaluation of {}\n\n`{}` on the dataset `{}`. Every number and its conventions are in `metrics.json`.\n\n",
        record.source, record.tool, record.data
    );
    for w in &record.warnings {
        let _ = writeln!(md, "> **Note:** {w}\n");
    }
    if let Some((file, rows)) = &figures.grid {
        let _ = writeln!(md, "## Comparison\n\n![comparison]({file})\n\nRows: {}.\n", rows.join(", "));
    }
    md.push_str("## Tables\n\n");
    for t in tables {
        md.push_str(&table(t));
    }
    if !figures.plots.is_empty() {
        md.push_str("## Per-azimuth plots\n\n");
        for (file, title) in &figures.plots {
            let _ = writeln!(md, "![{title}]({file})\n");
        }
    }
    if !figures.curves.is_empty() {
        md.push_str("## Training curves\n\n");
        for (file, title) in &figures.curves {
            let _ = writeln!(md, "**{title}**\n\n![{title}]({file})\n");
        }
    }
    if !record.judge.is_empty() {
        let packets: Vec<&str> = record.judge.iter().map(|j| j.packet.as_str()).collect();
        let _ = writeln!(
            md,
            "## VLM judge\n\nPackets for the judge (views 135°, 180°, 225° and the frontal reference): {}. Scores appear \
             in the tables above only once a judge has answered them (`avatarback judge send`, then `eval` again).\n",
            packets.join(", ")
        );
    }
    md
}
