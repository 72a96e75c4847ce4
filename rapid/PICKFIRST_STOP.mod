MODULE PICKFIRST_STOP(SYSMODULE)

!////////////////////////////////////////////////////////////////////////////////
!// pickfirst's stop channel for open_abb's SERVER.mod: stop a running MoveL or
!// SearchL from outside (SERVER.mod reads nothing from its socket while it moves).
!// See docs/protocols/abb-rapid.md, "Stopping a motion".
!//
!//   request  "stop #"   on port 5002 (the driver's `stop_port`)
!//   reply    "stop 1"   once the robot stands still ("stop 0": not a stop request)
!//
!// This is the contract pickfirst's ABB emulator (sim/devices/abb_server.py)
!// implements and the driver is tested against. It has not been run on a
!// controller by the pickfirst developers: try it on a virtual controller
!// (RobotStudio) before a real cell.
!//
!// Install:
!//  1. A background task (Multitasking, option 623-1), semistatic, running
!//     PfStopMain below. Configure a virtual digital output doPickfirstStop.
!//  2. In SERVER.mod's task, connect a trap to the signal, e.g. at the start of
!//     main(), before the server loop:
!//
!//         VAR intnum intPickfirstStop;
!//         CONNECT intPickfirstStop WITH PickfirstStopTrap;
!//         ISignalDO doPickfirstStop, 1, intPickfirstStop;
!//
!//     and the trap (in SERVER.mod's module):
!//
!//         TRAP PickfirstStopTrap
!//             StopMove;         ! decelerate on the path
!//             ClearPath;        ! forget the rest of the MoveL / SearchL
!//             StartMove;        ! the motion instruction then ends where it stopped
!//             SetDO doPickfirstStop, 0;
!//         ENDTRAP
!//
!//     MoveL then answers "1 1 " as done; SearchL ends with ERR_WHLSEARCH, which
!//     PICKFIRST_SEARCH.mod answers as "no hit" with the pose it stopped at.
!////////////////////////////////////////////////////////////////////////////////

VAR socketdev pfServer;
VAR socketdev pfClient;

PROC PfStopMain()
    VAR string request;
    SocketCreate pfServer;
    SocketBind pfServer, GetSysInfo(\LanIp), 5002;
    SocketListen pfServer;
    WHILE TRUE DO
        SocketAccept pfServer, pfClient \Time:=WAIT_MAX;
        WHILE TRUE DO
            SocketReceive pfClient \Str:=request \Time:=WAIT_MAX;
            IF StrMatch(request, 1, "stop") <= StrLen(request) THEN
                SetDO doPickfirstStop, 1;
                WaitDO doPickfirstStop, 0 \MaxTime:=2;   ! the trap has run
                WaitRob \ZeroSpeed;                     ! standing still
                SocketSend pfClient \Str:="stop 1";
            ELSE
                SocketSend pfClient \Str:="stop 0";
            ENDIF
        ENDWHILE
    ENDWHILE
ERROR
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT THEN
        SocketClose pfClient;
        RETRY;
    ENDIF
ENDPROC

ENDMODULE
