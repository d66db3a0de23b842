//! The keyboard source's terminal: when stdin is a terminal, [`KeyMode::enable`] turns off line
//! buffering and echo (keys arrive as they are pressed, not at Enter) and restores the terminal
//! when dropped. Ctrl-C still interrupts (signals stay on). Not a terminal (a pipe, a file):
//! nothing changes.

/// The terminal's previous settings, restored on drop.
pub struct KeyMode {
    saved: libc::termios,
}

impl KeyMode {
    /// Key-at-a-time input on stdin if it is a terminal; `None` otherwise (or if the terminal
    /// refuses).
    pub fn enable() -> Option<KeyMode> {
        // SAFETY: isatty only inspects the descriptor number.
        #[allow(unsafe_code)]
        let tty = unsafe { libc::isatty(libc::STDIN_FILENO) } == 1;
        if !tty {
            return None;
        }
        let mut t = std::mem::MaybeUninit::<libc::termios>::zeroed();
        // SAFETY: tcgetattr fills the termios we own through a valid pointer; on failure we
        // do not read it.
        #[allow(unsafe_code)]
        let saved = unsafe {
            if libc::tcgetattr(libc::STDIN_FILENO, t.as_mut_ptr()) != 0 {
                return None;
            }
            t.assume_init()
        };
        let mut raw = saved;
        raw.c_lflag &= !(libc::ICANON | libc::ECHO);
        raw.c_cc[libc::VMIN] = 1;
        raw.c_cc[libc::VTIME] = 0;
        // SAFETY: tcsetattr reads the termios we pass by reference.
        #[allow(unsafe_code)]
        let ok = unsafe { libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &raw) } == 0;
        ok.then_some(KeyMode { saved })
    }
}

impl Drop for KeyMode {
    fn drop(&mut self) {
        // SAFETY: restores the settings read in `enable` on the same descriptor.
        #[allow(unsafe_code)]
        unsafe {
            libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &self.saved);
        }
    }
}
