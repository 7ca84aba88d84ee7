//! Real-time set-up on this machine. Where the OS grants (root or CAP_SYS_NICE) the tests
//! check that the policy really changed and put it back; where it refuses they check that the
//! grant says how to grant it. Either way the test passes on both kinds of machine.

use robocap_rt::{apply, GrantStatus, RtRequest};

/// (policy, priority) of the calling thread.
fn current_policy() -> (i32, i32) {
    let mut policy = 0;
    // SAFETY: sched_param is plain integers; all-zero is valid.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    // SAFETY: the calling thread is alive; both out-pointers are valid and writable.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    assert_eq!(rc, 0);
    (policy, param.sched_priority)
}

fn back_to_sched_other() {
    // SAFETY: all-zero sched_param is priority 0, the one SCHED_OTHER requires.
    let param: libc::sched_param = unsafe { std::mem::zeroed() };
    // SAFETY: the calling thread is alive; `param` is valid for reads.
    let rc =
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
    assert_eq!(rc, 0, "could not return to SCHED_OTHER");
}

#[test]
fn fifo_priority_ten_on_a_core_is_granted_or_refused_with_a_remedy() {
    let core = core_affinity::get_core_ids().unwrap()[0].id;
    // On a thread of its own so nothing else of the harness runs at FIFO or pinned.
    std::thread::spawn(move || {
        let request = RtRequest {
            core: Some(core),
            priority: Some(10),
            lock_memory: false,
        };
        let grant = apply(&request).unwrap();
        assert_eq!(grant.request, request);
        assert_eq!(grant.lock_memory, GrantStatus::NotRequested);
        let text = grant.to_string();
        assert!(text.contains(&format!("core {core}: pinned")), "{text}");

        match &grant.priority {
            GrantStatus::Granted => {
                assert_eq!(current_policy(), (libc::SCHED_FIFO, 10));
                assert!(text.contains("SCHED_FIFO 10: granted"), "{text}");
                assert!(grant.warnings().is_empty(), "{:?}", grant.warnings());
                back_to_sched_other();
                assert_eq!(current_policy(), (libc::SCHED_OTHER, 0));
            }
            GrantStatus::Refused { why, how_to_grant } => {
                assert!(!why.is_empty());
                assert!(how_to_grant.contains("rtprio") || how_to_grant.contains("rt_runtime"));
                assert!(text.contains("SCHED_FIFO 10: refused"), "{text}");
                assert_eq!(grant.warnings().len(), 1);
                assert_eq!(current_policy().0, libc::SCHED_OTHER);
            }
            GrantStatus::NotRequested => panic!("priority was requested"),
        }

        let throttled = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
            .ok()
            .and_then(|s| s.trim().parse::<i64>().ok())
            .is_some_and(|v| v >= 0);
        let granted = grant.priority == GrantStatus::Granted;
        assert_eq!(
            grant.rt_throttle.is_some(),
            throttled && granted,
            "{grant:?}"
        );
        if throttled && granted {
            assert!(text.contains("RT throttling"), "{text}");
        }
        println!("{text}");
    })
    .join()
    .unwrap();
}

#[test]
fn locking_memory_is_granted_or_refused_with_a_remedy() {
    let grant = apply(&RtRequest {
        lock_memory: true,
        ..RtRequest::default()
    })
    .unwrap();
    println!("{grant}");
    match &grant.lock_memory {
        GrantStatus::Granted => {
            // SAFETY: munlockall takes no arguments; it undoes our mlockall for the process.
            let rc = unsafe { libc::munlockall() };
            assert_eq!(rc, 0);
            assert!(grant.to_string().contains("mlockall: locked"));
        }
        GrantStatus::Refused { how_to_grant, .. } => {
            assert!(how_to_grant.contains("memlock unlimited"), "{how_to_grant}");
            assert!(how_to_grant.contains("cap_ipc_lock"), "{how_to_grant}");
        }
        GrantStatus::NotRequested => panic!("memory locking was requested"),
    }
}
