//! Wall-clock time as UTC calendar fields, for file names and log headers (no time-zone
//! database: UTC only).

/// A UTC time of day on a Gregorian date, to the second.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtcTime {
    /// Year.
    pub year: i64,
    /// Month, 1..=12.
    pub month: u32,
    /// Day of the month, 1..=31.
    pub day: u32,
    /// Seconds since midnight, 0..86400.
    pub second_of_day: u32,
}

impl UtcTime {
    /// Now, from the system clock (the epoch if the clock is before 1970).
    pub fn now() -> UtcTime {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        UtcTime::from_unix_seconds(secs)
    }

    /// The time `secs` seconds after 1970-01-01T00:00:00Z.
    pub fn from_unix_seconds(secs: u64) -> UtcTime {
        let (year, month, day) = civil_from_days(i64::try_from(secs / 86_400).unwrap_or(0));
        UtcTime {
            year,
            month,
            day,
            second_of_day: u32::try_from(secs % 86_400).unwrap_or(0),
        }
    }

    /// `(hour, minute, second)`.
    fn hms(&self) -> (u32, u32, u32) {
        let s = self.second_of_day;
        (s / 3600, s % 3600 / 60, s % 60)
    }

    /// `YYYY-MM-DDTHH:MM:SSZ` (RFC 3339).
    pub fn rfc3339(&self) -> String {
        let (h, m, s) = self.hms();
        format!(
            "{:04}-{:02}-{:02}T{h:02}:{m:02}:{s:02}Z",
            self.year, self.month, self.day
        )
    }

    /// `YYYYMMDD-HHMMSS`, for file and directory names.
    pub fn compact(&self) -> String {
        let (h, m, s) = self.hms();
        format!("{:04}{:02}{:02}-{h:02}{m:02}{s:02}", self.year, self.month, self.day)
    }
}

/// The Gregorian date `(year, month, day)` of a day count since 1970-01-01
/// (H. Hinnant's algorithm).
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = u32::try_from(doy - (153 * mp + 2) / 5 + 1).unwrap_or(1);
    let m = u32::try_from(if mp < 10 { mp + 3 } else { mp - 9 }).unwrap_or(1);
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(20_806), (2026, 12, 19));
    }

    #[test]
    fn formats() {
        let t = UtcTime::from_unix_seconds(20_806 * 86_400 + 17 * 3600 + 30 * 60 + 5);
        assert_eq!(t.rfc3339(), "2026-12-19T17:30:05Z");
        assert_eq!(t.compact(), "20261219-173005");
    }
}
