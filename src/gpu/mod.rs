//! Thin ownership layer over ash (in progress).
