//! `report.html`: a static page (no scripts, no network) with the tables, the comparison grid and the plots; the
//! images sit beside it and the SVG plots are inlined, so the folder can be opened or served as it is.

use std::fmt::Write;

use super::plot::escape;
use super::tables::Table;
use super::Figures;
use crate::eval::record::EvalRecord;

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:0.5em 0}th,td{border:1px solid #bbb;padding:4px 8px;text-align:right}\
th:first-child,td:first-child{text-align:left}caption{font-weight:bold;text-align:left;padding:4px 0}\
p.note{font-size:0.9em;color:#555}img.figure{max-width:100%;image-rendering:pixelated}";

fn table(t: &Table) -> String {
    let mut out = format!("<table>\n<caption>{}</caption>\n<thead><tr>", escape(&t.title));
    for h in &t.header {
        let _ = write!(out, "<th>{}</th>", escape(h));
    }
    out.push_str("</tr></thead>\n<tbody>\n");
    for row in &t.rows {
        out.push_str("<tr>");
        for c in row {
            let _ = write!(out, "<td>{}</td>", escape(c));
        }
        out.push_str("</tr>\n");
    }
    let _ = writeln!(out, "</tbody>\n</table>\n<p class=\"note\">{}</p>", escape(&t.note));
    out
}

/// The HTML report; `svgs` are the plots' contents, in the order of `figures.plots`.
pub fn html(record: &EvalRecord, tables: &[Table], figures: &Figures, svgs: &[String]) -> String {
    let mut h = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>Evaluation of {0}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body>\n<h1>Evaluation of {0}</h1>\n<p><code>{1}</code> on the dataset \
         <code>{2}</code>. Every number and its conventions are in <a href=\"metrics.json\">metrics.json</a>.</p>\n",
        escape(&record.source),
        escape(&record.tool),
        escape(&record.data)
    );
    for w in &record.warnings {
        let _ = writeln!(h, "<p class=\"note\"><b>Note:</b> {}</p>", escape(w));
    }
    if let Some((file, rows)) = &figures.grid {
        let _ = writeln!(
            h,
            "<h2>Comparison</h2>\n<img class=\"figure\" id=\"comparison\" src=\"{}\" alt=\"comparison grid\">\n\
             <p class=\"note\">Rows: {}.</p>",
            escape(file),
            escape(&rows.join(", "))
        );
    }
    h.push_str("<h2>Tables</h2>\n");
    for t in tables {
        h.push_str(&table(t));
    }
    if !svgs.is_empty() {
        h.push_str("<h2>Per-azimuth plots</h2>\n");
        for svg in svgs {
            let _ = writeln!(h, "<figure>{svg}</figure>");
        }
    }
    if !figures.curves.is_empty() {
        h.push_str("<h2>Training curves</h2>\n");
        for (file, title) in &figures.curves {
            let _ = writeln!(
                h,
                "<figure><img class=\"figure\" src=\"{}\" alt=\"{1}\"><figcaption>{1}</figcaption></figure>",
                escape(file),
                escape(title)
            );
        }
    }
    if !record.judge.is_empty() {
        let packets: Vec<&str> = record.judge.iter().map(|j| j.packet.as_str()).collect();
        let _ = writeln!(
            h,
            "<h2>VLM judge</h2>\n<p>Packets for the judge: {}. Scores appear in the tables above only once a judge has \
             answered them (<code>avatarback judge send</code>, then <code>eval</code> again).</p>",
            escape(&packets.join(", "))
        );
    }
    h.push_str("</body>\n</html>\n");
    h
}
