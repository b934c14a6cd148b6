//! UTC times as history queries write them: RFC 3339 (`2026-12-17T09:30:00Z`, fractions and
//! `+hh:mm` offsets accepted), milliseconds since the Unix epoch, `now`, or a time back from
//! now (`-90s`, `-15m`, `-2h`, `-7d`). Civil-date arithmetic after Howard Hinnant's
//! days-from-civil algorithm (proleptic Gregorian calendar, no leap seconds, like Unix time).

const NS: i64 = 1_000_000_000;

fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// `2026-12-17T09:30:00.123Z` (milliseconds shown).
pub fn rfc3339(utc_ns: u64) -> String {
    let t = utc_ns as i64;
    let (days, rem) = (t.div_euclid(86_400 * NS), t.rem_euclid(86_400 * NS));
    let (y, m, d) = civil_from_days(days);
    let s = rem / NS;
    let ms = (rem % NS) / 1_000_000;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        s / 3600,
        s / 60 % 60,
        s % 60
    )
}

/// Parses one of the accepted forms into UTC ns; `now_ns` anchors `now` and relative times.
pub fn parse(text: &str, now_ns: u64) -> Result<u64, String> {
    let s = text.trim();
    let bad = || {
        format!(
            "expected an RFC 3339 time (2026-12-17T09:30:00Z), milliseconds since 1970, now, \
             or a time back from now (-90s, -15m, -2h, -7d), got {text:?}"
        )
    };
    if s == "now" {
        return Ok(now_ns);
    }
    if let Some(rel) = s.strip_prefix('-') {
        let (num, unit) = rel.split_at(rel.len().saturating_sub(1));
        let n: f64 = num.parse().map_err(|_| bad())?;
        let secs = match unit {
            "s" => 1.0,
            "m" => 60.0,
            "h" => 3600.0,
            "d" => 86_400.0,
            _ => return Err(bad()),
        };
        let back = n * secs * 1e9;
        if !back.is_finite() || back < 0.0 {
            return Err(bad());
        }
        return Ok(now_ns.saturating_sub(back as u64));
    }
    if s.bytes().all(|b| b.is_ascii_digit()) && !s.is_empty() {
        let ms: u64 = s.parse().map_err(|_| bad())?;
        return ms.checked_mul(1_000_000).ok_or_else(bad);
    }
    rfc3339_parse(s).ok_or_else(bad)
}

fn rfc3339_parse(s: &str) -> Option<u64> {
    let b = s.as_bytes();
    if b.len() < 20 || b[4] != b'-' || b[7] != b'-' || !matches!(b[10], b'T' | b't' | b' ') {
        return None;
    }
    let num = |r: std::ops::Range<usize>| -> Option<i64> {
        let t = s.get(r)?;
        t.bytes()
            .all(|c| c.is_ascii_digit())
            .then(|| t.parse().ok())?
    };
    let (y, mo, d) = (num(0..4)?, num(5..7)?, num(8..10)?);
    if b[13] != b':' || b[16] != b':' {
        return None;
    }
    let (h, mi, se) = (num(11..13)?, num(14..16)?, num(17..19)?);
    if !(1..=12).contains(&mo) || !(1..=31).contains(&d) || h > 23 || mi > 59 || se > 60 {
        return None;
    }
    let mut i = 19;
    let mut frac_ns = 0i64;
    if b.get(i) == Some(&b'.') {
        i += 1;
        let start = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        let digits = s.get(start..i)?;
        if digits.is_empty() {
            return None;
        }
        let padded = format!("{:0<9}", &digits[..digits.len().min(9)]);
        frac_ns = padded.parse().ok()?;
    }
    let offset_s = match s.get(i..)? {
        "Z" | "z" => 0,
        o if o.len() == 6 && (o.starts_with('+') || o.starts_with('-')) && &o[3..4] == ":" => {
            let oh: i64 = o.get(1..3)?.parse().ok()?;
            let om: i64 = o.get(4..6)?.parse().ok()?;
            let sign = if o.starts_with('-') { -1 } else { 1 };
            sign * (oh * 3600 + om * 60)
        }
        _ => return None,
    };
    let days = days_from_civil(y, mo, d);
    let secs = days * 86_400 + h * 3600 + mi * 60 + se - offset_s;
    let ns = secs.checked_mul(NS)?.checked_add(frac_ns)?;
    u64::try_from(ns).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_round_trips_and_knows_the_epoch_and_leap_days() {
        assert_eq!(parse("1970-01-01T00:00:00Z", 0).unwrap(), 0);
        // 2024-02-29T12:00:00Z = 1709208000 s.
        let t = parse("2024-02-29T12:00:00Z", 0).unwrap();
        assert_eq!(t, 1_709_208_000 * 1_000_000_000);
        assert_eq!(rfc3339(t), "2024-02-29T12:00:00.000Z");
        let t = parse("2026-12-17T10:30:00.250+01:00", 0).unwrap();
        assert_eq!(rfc3339(t), "2026-12-17T09:30:00.250Z");
    }

    #[test]
    fn relative_times_count_back_from_now_and_garbage_is_refused() {
        let now = 10_000 * 1_000_000_000;
        assert_eq!(parse("now", now).unwrap(), now);
        assert_eq!(parse("-2h", now).unwrap(), now - 7200 * 1_000_000_000);
        assert_eq!(parse("-90s", now).unwrap(), now - 90 * 1_000_000_000);
        assert_eq!(parse("1500", now).unwrap(), 1_500_000_000);
        for bad in [
            "",
            "-2x",
            "-NaNh",
            "2026-13-01T00:00:00Z",
            "2026-12-17 09:30",
            "yesterday",
        ] {
            assert!(parse(bad, now).is_err(), "{bad:?}");
        }
    }
}
