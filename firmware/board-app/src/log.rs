//! The log: defmt's macros with feature `defmt` (the boards), nothing without it (the host,
//! whose tests read the events through [`crate::Board::event`]). Without defmt the arguments
//! are still evaluated by reference, so both builds check the same code.

macro_rules! log {
    ($level:ident, $fmt:literal $(, $arg:expr)* $(,)?) => {{
        #[cfg(feature = "defmt")]
        defmt::$level!($fmt $(, $arg)*);
        #[cfg(not(feature = "defmt"))]
        {
            $(let _ = &$arg;)*
        }
    }};
}

macro_rules! debug {
    ($($t:tt)*) => { $crate::log::log!(debug, $($t)*) };
}
macro_rules! info {
    ($($t:tt)*) => { $crate::log::log!(info, $($t)*) };
}
macro_rules! warning {
    ($($t:tt)*) => { $crate::log::log!(warn, $($t)*) };
}
macro_rules! error {
    ($($t:tt)*) => { $crate::log::log!(error, $($t)*) };
}

pub(crate) use {debug, error, info, log, warning};

/// A value logged with its `Debug` (defmt's `Debug2Format`).
#[cfg(feature = "defmt")]
pub(crate) fn debug2<T: core::fmt::Debug + ?Sized>(value: &T) -> defmt::Debug2Format<'_, T> {
    defmt::Debug2Format(value)
}

/// A value logged with its `Debug` (nothing is logged without defmt).
#[cfg(not(feature = "defmt"))]
pub(crate) fn debug2<T: core::fmt::Debug + ?Sized>(value: &T) -> &T {
    value
}
