//! [`counters!`]: the live counters of an I/O thread and their snapshot,
//! written once.
//!
//! Every I/O thread counts what it does in [`Counter`](super::Counter)s that whoever reports
//! reads while it runs, and hands back a plain, serializable copy of them when it is joined.
//! Written by hand, that is three lists of the same names (the counters, the snapshot's
//! fields, the function copying one into the other) that must not drift apart; the macro
//! takes the list once and writes all three, each snapshot field carrying its counter's doc.

/// Declares a struct of [`Counter`](crate::io::Counter)s, a `Copy + Serialize` struct of their
/// values with the same field names and docs, and a method on the first that reads the
/// second.
///
/// ```ignore
/// counters! {
///     /// Counters of a running reader.
///     pub struct ReaderStats;
///     /// A snapshot of [`ReaderStats`].
///     pub struct ReaderCounts;
///     /// The counters now.
///     pub fn counts;
///     {
///         /// Lines seen.
///         lines,
///     }
///     // Optional: counters kept in a nested struct (e.g. a port's health), flattened into
///     // the snapshot. Their docs there say what they count.
///     port: PortHealth { read_errors, open_failures, reopens }
/// }
/// ```
macro_rules! counters {
    (
        $(#[$smeta:meta])* $svis:vis struct $Stats:ident;
        $(#[$cmeta:meta])* $cvis:vis struct $Counts:ident;
        $(#[$fnmeta:meta])* $fnvis:vis fn $snapshot:ident;
        { $( $(#[$fmeta:meta])* $field:ident ),* $(,)? }
        $( $(#[$nmeta:meta])* $nested:ident : $Nested:ident { $( $nfield:ident ),* $(,)? } )?
    ) => {
        $(#[$smeta])*
        #[derive(Debug, Default)]
        $svis struct $Stats {
            $( $(#[$fmeta])* pub $field: $crate::io::Counter, )*
            $( $(#[$nmeta])* pub $nested: $Nested, )?
        }

        $(#[$cmeta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
        $cvis struct $Counts {
            $( $(#[$fmeta])* pub $field: u64, )*
            $( $(
                #[doc = concat!("See [`", stringify!($Nested), "::", stringify!($nfield), "`].")]
                pub $nfield: u64,
            )* )?
        }

        impl $Stats {
            $(#[$fnmeta])*
            $fnvis fn $snapshot(&self) -> $Counts {
                $Counts {
                    $( $field: self.$field.get(), )*
                    $( $( $nfield: self.$nested.$nfield.get(), )* )?
                }
            }
        }
    };
}
pub(crate) use counters;

#[cfg(test)]
mod tests {
    /// Stand-in for a nested struct of counters.
    #[derive(Debug, Default)]
    pub struct Inner {
        /// Inner count.
        pub c: crate::io::Counter,
    }

    super::counters! {
        /// Test stats.
        pub struct Stats;
        /// Test counts.
        pub struct Counts;
        /// Now.
        pub fn counts;
        {
            /// A.
            a,
            /// B.
            b,
        }
        /// Nested.
        inner: Inner { c }
    }

    #[test]
    fn the_snapshot_copies_every_counter_by_name() {
        let s = Stats::default();
        s.a.add(1);
        s.b.add(2);
        s.inner.c.add(3);
        assert_eq!(s.counts(), Counts { a: 1, b: 2, c: 3 });
        assert_eq!(
            serde_json::to_string(&s.counts()).unwrap(),
            r#"{"a":1,"b":2,"c":3}"#
        );
    }
}
